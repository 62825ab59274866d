"""Bridges for XR apps that cannot run zenoh: ``hapticalign gateway ws`` (docs/clients.md)."""
