"""The operator's commands: status, session commands, keys, configuration check, recording repair, and why a station cannot be reached."""
