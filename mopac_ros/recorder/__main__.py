from mopac_ros.recorder.recorder_node import main

main()
