"""The suite's shared fixtures. This file's folder goes on ``sys.path`` (pytest's rootdir-relative
import), so every test, in whatever room of ``tests/``, imports its helpers as ``support.<name>``."""
