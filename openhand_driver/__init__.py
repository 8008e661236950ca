"""openhand_driver."""
