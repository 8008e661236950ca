"""mopac_core."""
