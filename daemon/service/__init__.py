"""The daemon process: the composition root, its threads, zenoh, the recording pipe, status, systemd's protocols."""
