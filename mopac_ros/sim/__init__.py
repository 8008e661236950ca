"""The MuJoCo simulation of the Model Q hand: physics (`hand_sim`, `hand_model/`), the
Gymnasium envs (`gym_envs`) and the sim node (`python -m mopac_ros.sim`)."""
