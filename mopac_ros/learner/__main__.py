from mopac_ros.learner.learner_node import main

main()
