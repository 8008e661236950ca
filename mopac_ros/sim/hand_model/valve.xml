<!-- Penta-valve below the hand: five spokes on a hinge that is back-driven through the
     353.5:1 gearbox of a torque-off Dynamixel (armature, damping, breakaway friction). -->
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
    <body name="valve" pos="0 0 0.39" childclass="valve">
      <joint name="valve"/>
      <geom name="valve_hub" type="cylinder" size="0.012 0.008" mass="0.02"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.04200 0.00000 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.01298 0.03994 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 -0.03398 0.02469 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 -0.03398 -0.02469 0" mass="0.005"/>
      <geom type="capsule" size="0.006" fromto="0 0 0 0.01298 -0.03994 0" mass="0.005"/>
      <geom type="cylinder" size="0.005 0.03" pos="0 0 -0.035" contype="0" conaffinity="0" rgba="0.4 0.4 0.4 1"/>
    </body>
  </worldbody>
</mujoco>
