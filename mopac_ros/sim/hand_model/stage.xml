<!-- Floor, lights and the camera that looks up at the work space from below (about 0.3 m from
     the apple's tag, tilted 19 degrees off the palm axis). Shadows are off for rendering speed. -->
<mujoco model="stage">
  <visual>
    <global offwidth="1280" offheight="960"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.55 0.6 0.65" rgb2="0.45 0.5 0.55"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.01" material="grid" contype="2" conaffinity="2"/>
    <light name="under" pos="0.05 0 0.05" dir="0 0 1" castshadow="false" diffuse="0.6 0.6 0.6"/>
    <light name="top" pos="0 0 1.2" dir="0 0 -1" castshadow="false" diffuse="0.4 0.4 0.4"/>
    <camera name="tag_cam" pos="0.1 0 0.067" xyaxes="0 1 0 0.943 0 0.333" fovy="45"/>
    <camera name="side" pos="0.35 -0.35 0.5" xyaxes="0.707 0.707 0 -0.1 0.1 0.99" fovy="40"/>
  </worldbody>
</mujoco>
