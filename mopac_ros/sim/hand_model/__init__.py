"""MJCF model of the Model Q hand with its valve, knob, apple and crane scenes."""
