"""The learner node (`python -m mopac_ros.learner`) and its ROS-free learning loop (`learning`,
`training_process`)."""
