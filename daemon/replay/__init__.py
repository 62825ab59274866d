"""Recorded sessions re-run offline through the station core, compared with what was recorded, and the golden sessions."""
