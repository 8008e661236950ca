"""The MCAP recorder node (`python -m mopac_ros.recorder`) and its ROS-free MCAP modules."""
