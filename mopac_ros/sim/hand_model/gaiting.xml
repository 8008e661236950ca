<!-- Finger gaiting: an apple-sized free object with an AprilTag card on its underside, tethered
     by a rope (spatial tendon) that runs from its top through a hole in the palm to a winch.
     The winch is a slide joint that reels the rope in (position actuator, metres); the rope
     only pulls (a tendon length limit), so it hangs slack while the hand holds the apple. -->
<mujoco model="model_q_gaiting">
  <include file="hand.xml"/>
  <include file="stage.xml"/>
  <asset>
    <texture name="tag" type="2d" file="tag.png"/>
    <material name="tag" texture="tag" specular="0" shininess="0" reflectance="0"/>
  </asset>
  <worldbody>
    <body name="apple" pos="0 0 0.386">
      <freejoint name="apple"/>
      <geom name="apple" type="sphere" size="0.036" mass="0.068" friction="1.0 0.005 0.0001"
            contype="3" conaffinity="3" rgba="0.75 0.1 0.08 1"/>
      <!-- The tag holder: a post from the apple's underside to a card 24 mm below its surface.
           Fingertips that touch the apple stay within 52 mm of its centre, so none comes
           between the card (61 mm out) and a camera below it. -->
      <geom name="tag_post" type="cylinder" size="0.004 0.012" pos="0 0 -0.048" mass="0.002"
            friction="1.0 0.005 0.0001" contype="3" conaffinity="3" rgba="0.9 0.9 0.88 1"/>
      <geom name="tag_card" type="box" size="0.018 0.018 0.0005" pos="0 0 -0.0605" material="tag"
            mass="0.001" friction="1.0 0.005 0.0001" contype="3" conaffinity="3"/>
      <!-- the tag's frame as pupil-apriltags reports it (z into the card, seen from below);
           sites are bookkeeping, in group 4, which the renderer does not draw -->
      <site name="tag" pos="0 0 -0.061" size="0.002" group="4"/>
      <site name="apple_eye" pos="0 0 0.036" size="0.002" group="4"/>
    </body>
    <body name="winch" pos="0 0 0.55">
      <joint name="winch" type="slide" axis="0 0 1" range="0 0.5" damping="20" armature="0.5"/>
      <geom type="cylinder" size="0.012 0.01" mass="0.05" contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>
      <site name="crane_hook" pos="0 0 0" size="0.002" group="4"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="rope" limited="true" range="0 0.6" width="0.0015" rgba="0.9 0.9 0.8 1">
      <site site="crane_hook"/>
      <site site="crane_hole"/>
      <site site="apple_eye"/>
    </spatial>
  </tendon>
  <actuator>
    <position name="winch" joint="winch" kp="300" forcerange="-15 15" ctrlrange="0 0.5" group="2"/>
  </actuator>
</mujoco>
