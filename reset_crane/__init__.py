"""reset_crane."""
