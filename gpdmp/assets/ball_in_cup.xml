<!--
  Ball-in-a-cup MJCF template (planar: the cup moves in y-z, x is out of the plane).
  Filled in by worker.sim.model.build_mjcf with string.Template (dollar-sign placeholders).

  Frame: world origin = rim centre of the cup at qpos 0; the cup joints' qpos is the rim
  position (y, z) in metres, which is what the DMP commands. The string is one spatial tendon
  from the anchor (under the cup floor) to the ball centre with a one-sided limit 0..L: taut at
  L, slack below. It does not wrap around the cup (harmless: it is slack once the ball is in).
-->
<mujoco model="ball_in_cup">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="$timestep" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <size memory="2M"/>

  <default>
    <geom friction="$friction 0.005 0.0001" solref="$contact_timeconst 1" condim="3"/>
    <joint limited="false" armature="0" damping="0"/>
  </default>

  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1"/>
    <body name="cup" pos="0 0 0" gravcomp="1">
      <joint name="cup_y" type="slide" axis="0 1 0"/>
      <joint name="cup_z" type="slide" axis="0 0 1"/>
      <!-- Inertia is given explicitly so the cup mass does not depend on the wall volume. -->
      <inertial pos="0 0 $cup_com_z" mass="$cup_mass" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="cup_floor" type="box" mass="0" contype="1" conaffinity="0"
            pos="0 0 $floor_z" size="$half_width $floor_half_y $half_wall" rgba="0.8 0.3 0.2 1"/>
      <geom name="cup_wall_left" type="box" mass="0" contype="1" conaffinity="0"
            pos="0 -$wall_y $wall_z" size="$half_width $half_wall $half_depth"
            rgba="0.8 0.3 0.2 1"/>
      <geom name="cup_wall_right" type="box" mass="0" contype="1" conaffinity="0"
            pos="0 $wall_y $wall_z" size="$half_width $half_wall $half_depth"
            rgba="0.8 0.3 0.2 1"/>
      <!-- The walls bound the cup along y; their x size only matters for looks (planar ball). -->
      <site name="rim" pos="0 0 0" size="0.005" rgba="0 1 0 1"/>
      <site name="anchor" pos="0 0 $anchor_z" size="0.004" rgba="1 1 0 1"/>
    </body>

    <!-- The ball hangs at rest at qpos 0: its body sits L below the anchor. -->
    <body name="ball" pos="0 0 $ball_z">
      <joint name="ball_y" type="slide" axis="0 1 0"/>
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="$ball_radius" mass="$ball_mass"
            contype="0" conaffinity="1" rgba="0.2 0.4 0.9 1"/>
      <site name="ball" pos="0 0 0" size="0.003"/>
    </body>
  </worldbody>

  <tendon>
    <spatial name="string" limited="true" range="0 $length" width="0.001"
             solreflimit="$string_timeconst 1" solimplimit="$string_impedance $string_impedance 0.001">
      <site site="anchor"/>
      <site site="ball"/>
    </spatial>
  </tendon>

  <actuator>
    <!-- Position + velocity actuators with the DMP's position and velocity as controls:
         a position actuator alone lags ~2 cm at 1.4 m/s. -->
    <position name="pos_y" joint="cup_y" kp="$kp" forcerange="-$force_limit $force_limit"/>
    <position name="pos_z" joint="cup_z" kp="$kp" forcerange="-$force_limit $force_limit"/>
    <velocity name="vel_y" joint="cup_y" kv="$kv" forcerange="-$force_limit $force_limit"/>
    <velocity name="vel_z" joint="cup_z" kv="$kv" forcerange="-$force_limit $force_limit"/>
  </actuator>

  <sensor>
    <framepos name="ball_pos" objtype="site" objname="ball"/>
    <framepos name="rim_pos" objtype="site" objname="rim"/>
    <tendonpos name="string_length" tendon="string"/>
  </sensor>
</mujoco>
