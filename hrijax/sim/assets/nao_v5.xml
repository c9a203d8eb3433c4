<!--
  Nao H25 V5 upper body for MuJoCo / MJX, written from SoftBank's published kinematics
  (link offsets, joint axes, ranges, velocity and torque limits, masses, centres of mass
  and inertias as documented by SoftBank Robotics for V4/V5/V6, which share the arm
  kinematics). Primitive geoms only: SoftBank's meshes are not shipped.

  Frames follow the Nao convention: x forward, y left, z up, all joint frames aligned
  with the torso at the zero configuration (arms stretched forward). The torso is fixed
  to the world at standing height (0.3335 m: hip offset 85 mm + thigh 100 mm + tibia
  102.9 mm + foot height 45.11 mm); the legs are not modelled. The hands' open/close
  DOF (LHand/RHand, 2 mg in the URDF) is not modelled; the end-effector sites sit at
  SoftBank's gripper offset (HandOffsetX 57.75 mm, HandOffsetZ -12.31 mm).

  Servos: position actuators (kp, kv) on reflected motor inertia (armature), clipped at
  the documented stall torques (forcerange), with gravity compensation on the moving
  bodies (the Nao's servo loop holds a pose without sag); velocity limits are enforced
  by the rollout's rate limiter (hrijax.sim.rollout), not by MuJoCo.
-->
<mujoco model="nao_v5">
  <compiler angle="radian" autolimits="true"/>
  <!-- Joint ranges are enforced on the servo commands (hrijax.sim.rollout clips them), not
       as MuJoCo limit constraints: with the servos tracking in-range setpoints the joints
       stay in range, and MJX steps about 3x faster without the constraint solver. -->
  <option timestep="0.005" integrator="Euler" gravity="0 0 -9.81">
    <flag limit="disable"/>
  </option>

  <default>
    <joint damping="0.05" armature="0.005" limited="true"/>
    <geom contype="0" conaffinity="0" rgba="0.85 0.85 0.9 1" density="0"/>
    <position kp="32" kv="1.2" forcelimited="true"/>
    <site size="0.006" rgba="1 0.3 0.2 1"/>
  </default>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.3 0.3 0.3 1"/>
    <body name="torso" pos="0 0 0.3335">
      <inertial pos="-0.00413 0 0.04342" mass="1.04956"
                fullinertia="0.00308361 0.0028835 0.0015924 1.43116e-05 -3.30211e-05 -2.70793e-05"/>
      <geom name="torso_geom" type="box" size="0.04 0.06 0.07" pos="-0.01 0 0.045"/>
      <site name="torso_plate" pos="0.055 0 0.06"/>
      <body name="Neck" gravcomp="1" pos="0 0 0.1265">
        <inertial pos="-1e-05 0 -0.02742" mass="0.07842"
                  fullinertia="1.60324e-05 1.70394e-05 5.53372e-06 1.57e-09 3.16276e-09 -5.295e-08"/>
        <joint name="HeadYaw" axis="0 0 1" range="-2.08567 2.08567"/>
        <body name="Head" gravcomp="1">
          <inertial pos="-0.00112 0 0.05258" mass="0.60533"
                    fullinertia="0.000957766 0.000816836 0.000984976 8.78814e-06 5.33702e-06 -2.99579e-05"/>
          <joint name="HeadPitch" axis="0 1 0" range="-0.671952 0.514872"/>
          <geom name="head_geom" type="sphere" size="0.055" pos="0 0 0.055"/>
          <site name="gaze" pos="0.05871 0 0.06364"/>
        </body>
      </body>

      <body name="LShoulder" gravcomp="1" pos="0 0.098 0.1">
        <inertial pos="-0.00165 -0.02663 0.00014" mass="0.09304"
                  fullinertia="1.83025e-05 1.39005e-05 2.01862e-05 2.06011e-06 1.88776e-09 -3.66592e-07"/>
        <joint name="LShoulderPitch" axis="0 1 0" range="-2.08567 2.08567"/>
        <body name="LBicep" gravcomp="1">
          <inertial pos="0.02455 0.00563 0.0033" mass="0.15777"
                    fullinertia="8.7181e-05 0.000274712 0.000241812 -2.53381e-05 -1.4213e-05 4.71439e-07"/>
          <joint name="LShoulderRoll" axis="0 0 1" range="-0.314159 1.32645"/>
          <geom name="LBicep_geom" type="capsule" fromto="0 0 0 0.09 0.015 0" size="0.025"/>
          <site name="LUpperArm_plate" pos="0.05 0.008 0.03"/>
          <body name="LElbow" gravcomp="1" pos="0.105 0.015 0">
            <inertial pos="-0.02744 0 -0.00014" mass="0.06483"
                      fullinertia="5.59588e-06 2.66179e-05 2.76294e-05 4.21e-09 2.92241e-07 -1.84e-09"/>
            <joint name="LElbowYaw" axis="1 0 0" range="-2.08567 2.08567"/>
            <body name="LForeArm" gravcomp="1">
              <inertial pos="0.02556 0.00281 0.00076" mass="0.07761"
                        fullinertia="2.46746e-05 3.83837e-05 3.59708e-05 3.23152e-06 1.58221e-06 1.39194e-07"/>
              <joint name="LElbowRoll" axis="0 0 1" range="-1.54462 -0.0349066"/>
              <geom name="LForeArm_geom" type="capsule" fromto="0 0 0 0.05 0 0" size="0.022"/>
              <site name="LLowerArm_plate" pos="0.03 0 0.025"/>
              <body name="l_wrist" gravcomp="1" pos="0.05595 0 0">
                <inertial pos="0.03434 -0.00088 0.00308" mass="0.18533"
                          fullinertia="6.86477e-05 0.000135756 0.000133228 1.15465e-07 -2.87254e-06 2.67539e-06"/>
                <joint name="LWristYaw" axis="1 0 0" range="-1.82387 1.82387"/>
                <geom name="LHand_geom" type="box" size="0.03 0.018 0.022" pos="0.035 0 0"/>
                <site name="LWrist_plate" pos="0.03 0 0.03"/>
                <site name="LHand" pos="0.05775 0 -0.01231"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <body name="RShoulder" gravcomp="1" pos="0 -0.098 0.1">
        <inertial pos="-0.00165 0.02663 0.00014" mass="0.09304"
                  fullinertia="1.83025e-05 1.39005e-05 2.01862e-05 -2.06011e-06 1.88776e-09 3.66592e-07"/>
        <joint name="RShoulderPitch" axis="0 1 0" range="-2.08567 2.08567"/>
        <body name="RBicep" gravcomp="1">
          <inertial pos="0.02455 -0.00563 0.0033" mass="0.15777"
                    fullinertia="0.000103401 0.00027077 0.000254529 5.48849e-05 -1.32643e-05 9.16707e-06"/>
          <joint name="RShoulderRoll" axis="0 0 1" range="-1.32645 0.314159"/>
          <geom name="RBicep_geom" type="capsule" fromto="0 0 0 0.09 -0.015 0" size="0.025"/>
          <site name="RUpperArm_plate" pos="0.05 -0.008 0.03"/>
          <body name="RElbow" gravcomp="1" pos="0.105 -0.015 0">
            <inertial pos="-0.02744 0 -0.00014" mass="0.06483"
                      fullinertia="5.59588e-06 2.66179e-05 2.76294e-05 4.21e-09 2.92241e-07 -1.84e-09"/>
            <joint name="RElbowYaw" axis="1 0 0" range="-2.08567 2.08567"/>
            <body name="RForeArm" gravcomp="1">
              <inertial pos="0.02556 -0.00281 0.00076" mass="0.07761"
                        fullinertia="2.47331e-05 3.84719e-05 3.59319e-05 -3.2418e-06 9.06451e-07 -1.38804e-07"/>
              <joint name="RElbowRoll" axis="0 0 1" range="0.0349066 1.54462"/>
              <geom name="RForeArm_geom" type="capsule" fromto="0 0 0 0.05 0 0" size="0.022"/>
              <site name="RLowerArm_plate" pos="0.03 0 0.025"/>
              <body name="r_wrist" gravcomp="1" pos="0.05595 0 0">
                <inertial pos="0.03434 0.00088 0.00308" mass="0.18533"
                          fullinertia="6.86477e-05 0.000135756 0.000133228 1.13165e-05 -2.87254e-06 3.68003e-06"/>
                <joint name="RWristYaw" axis="1 0 0" range="-1.82387 1.82387"/>
                <geom name="RHand_geom" type="box" size="0.03 0.018 0.022" pos="0.035 0 0"/>
                <site name="RWrist_plate" pos="0.03 0 0.03"/>
                <site name="RHand" pos="0.05775 0 -0.01213"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="HeadYaw" joint="HeadYaw" forcerange="-1.547 1.547"/>
    <position name="HeadPitch" joint="HeadPitch" forcerange="-1.532 1.532"/>
    <position name="LShoulderPitch" joint="LShoulderPitch" forcerange="-1.329 1.329"/>
    <position name="LShoulderRoll" joint="LShoulderRoll" forcerange="-1.7835 1.7835"/>
    <position name="LElbowYaw" joint="LElbowYaw" forcerange="-1.547 1.547"/>
    <position name="LElbowRoll" joint="LElbowRoll" forcerange="-1.532 1.532"/>
    <position name="LWristYaw" joint="LWristYaw" forcerange="-0.4075 0.4075"/>
    <position name="RShoulderPitch" joint="RShoulderPitch" forcerange="-1.329 1.329"/>
    <position name="RShoulderRoll" joint="RShoulderRoll" forcerange="-1.783 1.783"/>
    <position name="RElbowYaw" joint="RElbowYaw" forcerange="-1.547 1.547"/>
    <position name="RElbowRoll" joint="RElbowRoll" forcerange="-1.532 1.532"/>
    <position name="RWristYaw" joint="RWristYaw" forcerange="-0.4075 0.4075"/>
  </actuator>
</mujoco>
