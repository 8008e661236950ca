from mopac_ros.sim.sim_node import main

main()
