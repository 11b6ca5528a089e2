<!--
  Suspended aerial manipulator (SAM): a cable-suspended planar-thrust platform carrying a
  7-DoF Kinova Gen3 arm.  Facts and conventions: docs/plant.md (paper sections 2 and 5).

  Generalised coordinates, in the paper's order:
    q1 (z), q2 (y, the swing-up axis), q3 (x): three nested hinges at the suspension point;
    q4..q10: Kinova joint_1..joint_7.
  The arm's base_link is mounted 0.10 m below the platform's centre, flipped to point down
  (a half turn about x), and offset -23.04118 mm along y: the home pose's wrist, bent out of the
  swing plane, would put the system's centre of mass 15.1 mm off the swing plane (1.85 N m of
  gravity torque on q3, held by a constant F_y); the offset puts it back in the plane, so the
  platform hangs level and holding the home pose at rest takes no wrench.  The offset is the
  root of g(q_home)[q3] = 0 (docs/plant.md); elbow and wrist motions about the y-parallel axes
  keep it there along the whole planar swing.  With the flip q5, q7 and q9 turn about world -y
  at the home pose while q2 turns about +y.
  Platform wrench u_p = (F_x, F_y, tau_z) acts through a site transmission on `platform_site`
  (paper eq. 1: tau_p = J_u^T u_p).  Arm motors have Kinova's torque limits as force ranges.
  Contacts are off; the timestep is 1 ms (1 kHz control, paper section 5).
-->
<mujoco model="sam_kinova_gen3">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" energy="enable"/>
  </option>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>

  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <default class="link">
      <geom type="capsule" size="0.035" rgba="0.75 0.75 0.78 1"/>
    </default>
    <default class="joint_ring">
      <geom type="cylinder" size="0.045 0.03" rgba="0.2 0.2 0.22 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.82 0.82 0.85"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light pos="1.5 -2 4" dir="-0.4 0.5 -1" castshadow="false"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="grid"/>
    <geom name="crane_beam" type="box" pos="0 0 2.65" size="0.8 0.04 0.04" rgba="0.85 0.55 0.1 1"/>
    <camera name="side" pos="0 -4.2 1.6" xyaxes="1 0 0 0 0.2 1" fovy="45"/>

    <!-- suspension point; cable modelled as a rigid, taut rod (1.0 m, 0.3 kg) -->
    <body name="cable" pos="0 0 2.6">
      <joint name="q1" type="hinge" axis="0 0 1"/>
      <joint name="q2" type="hinge" axis="0 1 0"/>
      <joint name="q3" type="hinge" axis="1 0 0"/>
      <inertial pos="0 0 -0.5" mass="0.3" diaginertia="0.025 0.025 1e-6"/>
      <geom type="capsule" fromto="0 0 0 0 0 -1.0" size="0.006" rgba="0.1 0.1 0.1 1"/>

      <!-- platform, rigidly at the cable's lower end: 4.0 kg, principal inertia (0.0646, 0.0646, 0.0682) -->
      <body name="platform" pos="0 0 -1.0">
        <inertial pos="0 0 0" mass="4.0" diaginertia="0.0646 0.0646 0.0682"/>
        <geom type="box" size="0.22 0.22 0.04" rgba="0.15 0.35 0.7 1"/>
        <geom type="cylinder" pos="0.22 0.22 0.05" size="0.08 0.008" rgba="0.3 0.3 0.3 0.6"/>
        <geom type="cylinder" pos="-0.22 0.22 0.05" size="0.08 0.008" rgba="0.3 0.3 0.3 0.6"/>
        <geom type="cylinder" pos="0.22 -0.22 0.05" size="0.08 0.008" rgba="0.3 0.3 0.3 0.6"/>
        <geom type="cylinder" pos="-0.22 -0.22 0.05" size="0.08 0.008" rgba="0.3 0.3 0.3 0.6"/>
        <site name="platform_site" pos="0 0 0" size="0.02"/>

        <!-- Kinova Gen3, base pointing down, 0.10 m below the platform's centre -->
        <body name="base_link" pos="0 -0.02304118 -0.10" quat="0 1 0 0">
          <inertial pos="-0.000648 -0.000166 0.084487" mass="1.697"
                    diaginertia="0.00462407 0.00449437 0.00207755"
                    quat="0.999294 0.00139618 -0.0118387 0.035636"/>
          <geom class="link" fromto="0 0 0 0 0 0.15643" size="0.05"/>
          <body name="shoulder_link" pos="0 0 0.15643" quat="0 1 0 0">
            <joint name="q4" type="hinge" axis="0 0 1"/>
            <inertial pos="-2.3e-05 -0.010364 -0.07336" mass="1.3773"
                      diaginertia="0.00488868 0.00457 0.00135132"
                      quat="0.707051 0.0451246 -0.0453544 0.704263"/>
            <geom class="link" fromto="0 0 0 0 0.005375 -0.12838"/>
            <body name="half_arm_1_link" pos="0 0.005375 -0.12838" quat="1 1 0 0">
              <joint name="q5" type="hinge" axis="0 0 1" range="-2.24 2.24"/>
              <inertial pos="-4.4e-05 -0.09958 -0.013278" mass="1.1636"
                        diaginertia="0.0113017 0.011088 0.00102532"
                        quat="0.482348 0.516286 -0.516862 0.483366"/>
              <geom class="joint_ring"/>
              <geom class="link" fromto="0 0 0 0 -0.21038 -0.006375"/>
              <body name="half_arm_2_link" pos="0 -0.21038 -0.006375" quat="1 -1 0 0">
                <joint name="q6" type="hinge" axis="0 0 1"/>
                <inertial pos="-4.4e-05 -0.006641 -0.117892" mass="1.1636"
                          diaginertia="0.0111633 0.010932 0.00100671"
                          quat="0.706144 0.0213722 -0.0209128 0.707437"/>
                <geom class="link" fromto="0 0 0 0 0.006375 -0.21038"/>
                <body name="forearm_link" pos="0 0.006375 -0.21038" quat="1 1 0 0">
                  <joint name="q7" type="hinge" axis="0 0 1" range="-2.57 2.57"/>
                  <inertial pos="-1.8e-05 -0.075478 -0.015006" mass="0.9302"
                            diaginertia="0.00834839 0.008147 0.000598606"
                            quat="0.483678 0.515961 -0.515859 0.483455"/>
                  <geom class="joint_ring"/>
                  <geom class="link" fromto="0 0 0 0 -0.20843 -0.006375" size="0.03"/>
                  <body name="spherical_wrist_1_link" pos="0 -0.20843 -0.006375" quat="1 -1 0 0">
                    <joint name="q8" type="hinge" axis="0 0 1"/>
                    <inertial pos="1e-06 -0.009432 -0.063883" mass="0.6781"
                              diaginertia="0.00165901 0.001596 0.000346988"
                              quat="0.703558 0.0707492 -0.0707492 0.703558"/>
                    <geom class="link" fromto="0 0 0 0 0.00017505 -0.10593" size="0.03"/>
                    <body name="spherical_wrist_2_link" pos="0 0.00017505 -0.10593" quat="1 1 0 0">
                      <joint name="q9" type="hinge" axis="0 0 1" range="-2.09 2.09"/>
                      <inertial pos="1e-06 -0.045483 -0.00965" mass="0.6781"
                                diaginertia="0.00170087 0.001641 0.00035013"
                                quat="0.44426 0.550121 -0.550121 0.44426"/>
                      <geom class="joint_ring" size="0.035 0.025"/>
                      <geom class="link" fromto="0 0 0 0 -0.10593 -0.00017505" size="0.03"/>
                      <body name="bracelet_link" pos="0 -0.10593 -0.00017505" quat="1 -1 0 0">
                        <joint name="q10" type="hinge" axis="0 0 1"/>
                        <inertial pos="0.000281 0.011402 -0.029798" mass="0.5"
                                  diaginertia="0.000657336 0.000587019 0.000320645"
                                  quat="0.394358 0.596779 -0.577293 0.393789"/>
                        <geom class="link" fromto="0 0 0 0 0 -0.055" size="0.03" rgba="0.2 0.2 0.22 1"/>
                        <geom type="box" pos="0 0 -0.065" size="0.04 0.01 0.012" rgba="0.8 0.2 0.2 1"/>
                        <site name="end_effector" pos="0 0 -0.061525" size="0.012" rgba="1 0.2 0.2 1"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- platform wrench in the platform frame (paper eq. 1); limits are plant parameters -->
    <general name="F_x" site="platform_site" gear="1 0 0 0 0 0" forcerange="-20 20"/>
    <general name="F_y" site="platform_site" gear="0 1 0 0 0 0" forcerange="-20 20"/>
    <general name="tau_z" site="platform_site" gear="0 0 0 0 0 1" forcerange="-2 2"/>
    <!-- Kinova Gen3 joint torques: large actuators 39 N m (q4..q7), small 9 N m (q8..q10) -->
    <motor name="m4" joint="q4" forcerange="-39 39"/>
    <motor name="m5" joint="q5" forcerange="-39 39"/>
    <motor name="m6" joint="q6" forcerange="-39 39"/>
    <motor name="m7" joint="q7" forcerange="-39 39"/>
    <motor name="m8" joint="q8" forcerange="-9 9"/>
    <motor name="m9" joint="q9" forcerange="-9 9"/>
    <motor name="m10" joint="q10" forcerange="-9 9"/>
  </actuator>

  <keyframe>
    <!-- home: arm straight down, wrist bent out of the swing plane (q8 = q9 = pi/2) -->
    <key name="home" qpos="0 0 0 0 0 0 0 1.5707963267948966 1.5707963267948966 0"/>
  </keyframe>
</mujoco>
