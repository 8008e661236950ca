from mopac_ros.env.env_node import main

main()
