"""JSON Schemas of every zenoh payload (a package so the wheel carries them)."""
