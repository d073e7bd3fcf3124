<!--
  Throw-into-a-basket MJCF template (planar: everything moves in x-z, y is out of the plane).
  Filled in by gpdmp.environments.throw.sim.scene.build_mjcf with string.Template
  (dollar-sign placeholders).

  Frame: world origin = the hand's starting point; the hand joints' qpos is the hand position
  (x, z) in metres, which is what the DMP commands. The ball sits in the hand (same position at
  qpos 0) and is held there by the weld "grip" until its release: the worker switches the weld
  off through the rollout's controls (mjSTATE_EQ_ACTIVE). Hand and ball never collide, so the
  hand's motion after the release cannot touch the ball. The basket (an open box: floor and two
  walls) is a fixed body whose position, the rim centre, the worker sets per task (body_pos).
  Air drag: MuJoCo's inertia-box fluid model at the air density `density`.
-->
<mujoco model="throw">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="$timestep" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"
          density="$density" viscosity="0"/>
  <size memory="1M"/>

  <default>
    <geom friction="$friction 0.005 0.0001" solref="$contact_timeconst 1" condim="3"/>
    <joint limited="false" armature="0" damping="0"/>
  </default>

  <worldbody>
    <light pos="0 -2 3" dir="0 0.5 -1"/>
    <geom name="ground" type="plane" size="5 1 0.1" pos="0 0 $ground_z" contype="1"
          conaffinity="0" rgba="0.5 0.5 0.5 1"/>
    <body name="hand" pos="0 0 0" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0"/>
      <joint name="hand_z" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="$hand_mass" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="hand" type="box" size="0.04 0.03 0.01" pos="0 0 -$hand_offset" mass="0"
            contype="0" conaffinity="0" rgba="0.9 0.7 0.5 1"/>
      <site name="hand" pos="0 0 0" size="0.005"/>
    </body>

    <body name="ball" pos="0 0 0">
      <joint name="ball_x" type="slide" axis="1 0 0"/>
      <joint name="ball_z" type="slide" axis="0 0 1"/>
      <geom name="ball" type="sphere" size="$ball_radius" mass="$ball_mass" contype="0"
            conaffinity="1" rgba="0.8 0.9 0.2 1"/>
      <site name="ball" pos="0 0 0" size="0.003"/>
    </body>

    <!-- Rim centre at the body's origin; the walls bound the basket along x. -->
    <body name="basket" pos="1 0 0">
      <geom name="basket_floor" type="box" pos="0 0 $floor_z"
            size="$floor_half_x 0.1 $half_wall" contype="1" conaffinity="0" rgba="0.55 0.35 0.2 1"/>
      <geom name="basket_wall_near" type="box" pos="-$wall_x 0 $wall_z"
            size="$half_wall 0.1 $half_depth" contype="1" conaffinity="0" rgba="0.55 0.35 0.2 1"/>
      <geom name="basket_wall_far" type="box" pos="$wall_x 0 $wall_z"
            size="$half_wall 0.1 $half_depth" contype="1" conaffinity="0" rgba="0.55 0.35 0.2 1"/>
      <site name="rim" pos="0 0 0" size="0.005" rgba="0 1 0 1"/>
    </body>
  </worldbody>

  <equality>
    <weld name="grip" body1="ball" body2="hand" solref="$grip_timeconst 1"/>
  </equality>

  <actuator>
    <!-- Position + velocity actuators with the DMP's position and velocity as controls, as in
         ball-in-cup. -->
    <position name="pos_x" joint="hand_x" kp="$kp" forcerange="-$force_limit $force_limit"/>
    <position name="pos_z" joint="hand_z" kp="$kp" forcerange="-$force_limit $force_limit"/>
    <velocity name="vel_x" joint="hand_x" kv="$kv" forcerange="-$force_limit $force_limit"/>
    <velocity name="vel_z" joint="hand_z" kv="$kv" forcerange="-$force_limit $force_limit"/>
  </actuator>

  <sensor>
    <framepos name="ball_pos" objtype="site" objname="ball"/>
    <framepos name="hand_pos" objtype="site" objname="hand"/>
  </sensor>
</mujoco>
