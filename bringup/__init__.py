"""bringup: start a node graph from a profile, supervise it, shut it down in order; echo and
list topics. `python -m bringup --help`, docs/bringup.md."""
