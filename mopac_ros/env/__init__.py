"""The environment node (`python -m mopac_ros.env`): episodes, rewards and resets over the
hand's topics; its ROS-free loop is in `episode_loop`, built on `episodes`."""
