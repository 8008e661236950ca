"""The environment node (`python -m mopac_ros.env`): episodes, rewards and resets over the
hand's topics; its ROS-free episode logic is in `episodes`."""
