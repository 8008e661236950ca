<!-- Yale OpenHand Model Q, inverted above the work space (palm at z = 0.45 m, fingers down).
     Four servos: `twist` turns the power pair about the palm axis (z); `pair` winds one tendon
     that runs through both power fingers (a differential: the tendon balances the two fingers);
     `finger` and `thumb` each wind the tendon of one precision finger. Each finger has two
     compliant (spring) flexure joints and rubber pads. Servo spools are joints of their own, so a
     servo reports its spool angle and stalls at its torque limit when a finger is blocked. -->
<mujoco model="model_q">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.008" integrator="implicitfast" iterations="30" ls_iterations="10"/>

  <default>
    <default class="hand">
      <geom contype="0" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" rgba="0.75 0.75 0.72 1"/>
      <!-- a link's collision capsule carries the rubber pad's friction; the pad box is its look -->
      <default class="link">
        <geom type="capsule" size="0.008" mass="0.012" priority="1" friction="1.2 0.01 0.0001"/>
      </default>
      <default class="pad">
        <geom type="box" size="0.003 0.009 0.016" mass="0.002" contype="0" conaffinity="0"
              rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="mount">
        <geom type="box" size="0.011 0.012 0.007" pos="0 0 0.006" mass="0.01" contype="0"
              conaffinity="0" rgba="0.3 0.3 0.32 1"/>
      </default>
      <default class="flex">
        <joint type="hinge" axis="0 1 0" stiffness="0.06" damping="0.004" armature="0.0002"/>
      </default>
      <!-- a servo joint's damping is its motor's back-EMF, stall torque / no-load speed
           (4.1 N·m / 4.82 rad/s): at full drive the XM430 runs no faster than 46 rpm -->
      <default class="spool">
        <joint type="hinge" axis="0 0 1" damping="0.85" armature="0.01"/>
        <geom type="cylinder" size="0.008 0.005" mass="0.005" contype="0" conaffinity="0"
              rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="servo">
        <position kp="6" forcerange="-4.1 4.1" group="1"/>
      </default>
      <default class="cable">
        <tendon limited="true" range="-0.0024 1" solreflimit="0.016 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="palm" pos="0 0 0.45" childclass="hand">
      <geom name="palm" type="cylinder" size="0.056 0.014" pos="0 0 0.024" mass="0.3"/>
      <site name="crane_hole" pos="0 0 0.008" size="0.004" group="4"/>
      <body name="pair_spool" pos="-0.02 0.03 0.043"><joint name="pair_spool" class="spool"/><geom class="spool"/></body>
      <body name="finger_spool" pos="0 0.03 0.043"><joint name="finger_spool" class="spool"/><geom class="spool"/></body>
      <body name="thumb_spool" pos="0.02 0.03 0.043"><joint name="thumb_spool" class="spool"/><geom class="spool"/></body>

      <body name="turntable" pos="0 0 0.008">
        <joint name="twist" type="hinge" axis="0 0 1" range="-0.8 0.8" damping="0.85" armature="0.01"/>
        <geom name="turntable" type="cylinder" size="0.05 0.002" mass="0.05" rgba="0.3 0.3 0.32 1"/>
        <body name="pair_a_base" pos="0.04 0 -0.008">
          <geom class="mount"/>
          <body name="pair_a_proximal">
            <joint name="pair_a_j1" class="flex" springref="-0.3" range="-0.3 1.6"/>
            <geom class="link" fromto="0 0 0 0 0 -0.05"/>
            <geom class="pad" pos="-0.007 0 -0.028"/>
            <body name="pair_a_distal" pos="0 0 -0.05">
              <joint name="pair_a_j2" class="flex" range="0 1.6"/>
              <geom class="link" fromto="0 0 0 0 0 -0.04"/>
              <geom class="pad" pos="-0.007 0 -0.022"/>
            </body>
          </body>
        </body>
        <body name="pair_b_base" pos="-0.04 0 -0.008" euler="0 0 3.14159265">
          <geom class="mount"/>
          <body name="pair_b_proximal">
            <joint name="pair_b_j1" class="flex" springref="-0.3" range="-0.3 1.6"/>
            <geom class="link" fromto="0 0 0 0 0 -0.05"/>
            <geom class="pad" pos="-0.007 0 -0.028"/>
            <body name="pair_b_distal" pos="0 0 -0.05">
              <joint name="pair_b_j2" class="flex" range="0 1.6"/>
              <geom class="link" fromto="0 0 0 0 0 -0.04"/>
              <geom class="pad" pos="-0.007 0 -0.022"/>
            </body>
          </body>
        </body>
      </body>

      <body name="finger_base" pos="0 0.04 0" euler="0 0 1.5707963">
        <geom class="mount"/>
        <body name="finger_proximal">
          <joint name="finger_j1" class="flex" springref="-0.3" range="-0.3 1.6"/>
          <geom class="link" fromto="0 0 0 0 0 -0.05"/>
          <geom class="pad" pos="-0.007 0 -0.028"/>
          <body name="finger_distal" pos="0 0 -0.05">
            <joint name="finger_j2" class="flex" range="0 1.6"/>
            <geom class="link" fromto="0 0 0 0 0 -0.04"/>
            <geom class="pad" pos="-0.007 0 -0.022"/>
          </body>
        </body>
      </body>
      <body name="thumb_base" pos="0 -0.04 0" euler="0 0 -1.5707963">
        <geom class="mount"/>
        <body name="thumb_proximal">
          <joint name="thumb_j1" class="flex" springref="-0.3" range="-0.3 1.6"/>
          <geom class="link" fromto="0 0 0 0 0 -0.05"/>
          <geom class="pad" pos="-0.007 0 -0.028"/>
          <body name="thumb_distal" pos="0 0 -0.05">
            <joint name="thumb_j2" class="flex" range="0 1.6"/>
            <geom class="link" fromto="0 0 0 0 0 -0.04"/>
            <geom class="pad" pos="-0.007 0 -0.022"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- length = r (q1 + q2) - R theta with r = 8 mm at the joints, R = 12 mm at the spool; the lower limit is the taut cable -->
    <fixed name="pair_cable" class="cable">
      <joint joint="pair_a_j1" coef="0.004"/><joint joint="pair_a_j2" coef="0.004"/>
      <joint joint="pair_b_j1" coef="0.004"/><joint joint="pair_b_j2" coef="0.004"/>
      <joint joint="pair_spool" coef="-0.012"/>
    </fixed>
    <fixed name="finger_cable" class="cable">
      <joint joint="finger_j1" coef="0.008"/><joint joint="finger_j2" coef="0.008"/>
      <joint joint="finger_spool" coef="-0.012"/>
    </fixed>
    <fixed name="thumb_cable" class="cable">
      <joint joint="thumb_j1" coef="0.008"/><joint joint="thumb_j2" coef="0.008"/>
      <joint joint="thumb_spool" coef="-0.012"/>
    </fixed>
  </tendon>

  <actuator>
    <position name="twist" class="servo" joint="twist" kp="8"/>
    <position name="pair" class="servo" joint="pair_spool"/>
    <position name="finger" class="servo" joint="finger_spool"/>
    <position name="thumb" class="servo" joint="thumb_spool"/>
  </actuator>
</mujoco>
