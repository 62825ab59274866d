"""The station's rules: pure inputs to outputs, no threads, no I/O, no clock of its own. The daemon and replay share them."""
