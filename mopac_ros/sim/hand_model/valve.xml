<!-- Penta-valve below the hand: five spokes on a hinge that is back-driven through the
     353.5:1 gearbox of a torque-off Dynamixel (armature, damping, breakaway friction).
     Height and spoke length place the spokes where closing fingertips meet them from below and
     the side and the open hand clears them: with the spokes lower (0.39 m, 42 mm) fully closed
     fingers curled over them and, opened, came to rest on top (a finger trap that stalled the
     valve); test_hand_sim checks the opened hand leaves the valve free after any grasp. -->
<mujoco model="model_q_valve">
  <include file="hand.xml"/>
  <include file="stage.xml"/>
  <default>
    <default class="valve">
      <geom contype="1" conaffinity="1" condim="3" friction="0.8 0.005 0.0001" rgba="0.8 0.25 0.2 1"/>
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="0.05" frictionloss="0.12"
             solreffriction="0.016 1"/>
    </default>
  </default>
  <worldbody>
    <body name="valve" pos="0 0 0.405" childclass="valve">
      <joint name="valve"/>
      <geom name="valve_hub" type="cylinder" size="0.012 0.008" mass="0.02"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.03600 0.00000 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.01112 0.03424 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 -0.02912 0.02116 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 -0.02912 -0.02116 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.01112 -0.03424 0" mass="0.005"/>
      <geom type="cylinder" size="0.005 0.03" pos="0 0 -0.035" contype="0" conaffinity="0" rgba="0.4 0.4 0.4 1"/>
    </body>
  </worldbody>
</mujoco>
