"""mopac_ros."""
