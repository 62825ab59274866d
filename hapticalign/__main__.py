import sys

from hapticalign.cli import main

sys.exit(main())
