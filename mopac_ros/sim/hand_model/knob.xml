<!-- Round knob below the hand on the same geared hinge as the penta-valve: nothing to push
     against, so the fingers must grasp it and turn it by friction. At the valve's height: lower
     (0.39 m) fully closed fingers curled over its top and, opened, stayed resting on it. -->
<mujoco model="model_q_knob">
  <include file="hand.xml"/>
  <include file="stage.xml"/>
  <default>
    <default class="valve">
      <geom contype="1" conaffinity="1" condim="3" friction="0.9 0.005 0.0001" rgba="0.2 0.35 0.8 1"/>
      <joint type="hinge" axis="0 0 1" armature="0.1" damping="0.05" frictionloss="0.12"
             solreffriction="0.016 1"/>
    </default>
  </default>
  <worldbody>
    <body name="valve" pos="0 0 0.405" childclass="valve">
      <joint name="valve"/>
      <geom name="knob" type="cylinder" size="0.024 0.014" mass="0.04"/>
      <geom type="box" size="0.02 0.003 0.0015" pos="0 0 -0.0145" contype="0" conaffinity="0"
            rgba="1 1 1 1"/>
      <geom type="cylinder" size="0.005 0.03" pos="0 0 -0.044" contype="0" conaffinity="0" rgba="0.4 0.4 0.4 1"/>
    </body>
  </worldbody>
</mujoco>
