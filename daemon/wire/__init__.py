"""What crosses the daemon's edges: incoming payloads checked and converted, the configuration and its settings."""
