<!-- biped10_xl330: two legs of five XL330-M288-T servos each (hip roll, hip pitch, knee, ankle
     pitch, ankle roll), the hobby layout of a small Dynamixel biped, under a printed hip frame
     carrying an OpenRB-150, a 2S LiPo and a BNO055 IMU. 3-D on a free root.
     Units: m, kg, rad. x forward, y left, z up. Pitch hinges turn about +y (a positive angle
     swings the limb's lower end backward, toward -x; a positive ankle angle tips the toe down);
     roll hinges turn about +x (a positive angle swings the lower end toward +y, outward on the
     left leg). Masses and sizes: docs/servo_robots.md (bill of materials). Servo housings are
     the geoms named servo_<joint> (class servo): the loader (sim/servo_body.py) gives them the
     mass and size of the manifest's servo model and adds the servo actuators. -->
<mujoco model="biped10_xl330">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" axis="0 1 0" limited="true"/>
    <geom rgba="0.55 0.55 0.6 1"/>
    <default class="servo">
      <!-- XL330-M288-T: 18 g, W 20 x H 34 x D 26 mm -->
      <geom type="box" size="0.010 0.013 0.017" mass="0.018" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="bracket">
      <geom type="capsule" size="0.006" rgba="0.9 0.9 0.92 1"/>
    </default>
  </default>
  <worldbody>
    <body name="torso" pos="0 0 0.20">
      <freejoint name="root"/>
      <!-- printed PLA hip frame, 70 x 90 x 8 mm outline; the board stands on it -->
      <geom name="frame" type="box" pos="0 0 0.012" size="0.035 0.045 0.004" mass="0.018"/>
      <geom name="board" type="box" pos="0 0 0.030" size="0.028 0.033 0.005" mass="0.015" rgba="0.1 0.4 0.8 1"/>
      <geom name="battery" type="box" pos="-0.012 0 0.050" size="0.0065 0.029 0.015" mass="0.029" rgba="0.8 0.5 0.1 1"/>
      <geom name="ubec" type="box" pos="0.014 0 0.046" size="0.004 0.012 0.009" mass="0.008" rgba="0.2 0.6 0.2 1"/>
      <geom name="imu" type="box" pos="0 0 0.038" size="0.013 0.010 0.002" mass="0.003" rgba="0.6 0.1 0.6 1"/>
      <geom name="cables" type="box" pos="0 0 0.020" size="0.03 0.04 0.001" mass="0.014" rgba="0.3 0.3 0.3 1"/>
      <geom name="servo_hip_roll_l" class="servo" pos="0 0.028 -0.004"/>
      <geom name="servo_hip_roll_r" class="servo" pos="0 -0.028 -0.004"/>
      <body name="pelvis_l" pos="0 0.030 -0.024">
        <joint name="hip_roll_l" axis="1 0 0" range="-0.35 0.35"/>
        <geom name="bracket_pelvis_l" class="bracket" fromto="0 0 0 0 0.018 -0.008" mass="0.004"/>
        <geom name="servo_hip_l" class="servo" pos="0 0.022 -0.008"/>
        <body name="thigh_l" pos="0 0.022 -0.018">
          <joint name="hip_l" range="-1.0 1.6"/>
          <geom name="bracket_thigh_l" class="bracket" fromto="0 0 0 0 0 -0.05" mass="0.005"/>
          <geom name="servo_knee_l" class="servo" pos="0 -0.005 -0.04"/>
          <body name="shank_l" pos="0 0 -0.05">
            <joint name="knee_l" range="-1.8 0.6"/>
            <geom name="bracket_shank_l" class="bracket" fromto="0 0 0 0 0 -0.05" mass="0.005"/>
            <geom name="servo_ankle_l" class="servo" pos="0 -0.005 -0.032"/>
            <body name="ankle_l" pos="0 0 -0.05">
              <joint name="ankle_l" range="-0.5 1.1"/>
              <geom name="servo_ankle_roll_l" class="servo" pos="0 0 -0.008"/>
              <body name="foot_l" pos="0 0 -0.022">
                <joint name="ankle_roll_l" axis="1 0 0" range="-0.35 0.35"/>
                <!-- printed sole 90 x 50 x 4 mm with a rubber pad, 12 mm below the roll axis -->
                <geom name="foot_l" type="box" pos="0.012 0 -0.012" size="0.045 0.025 0.002" mass="0.010" rgba="0.9 0.4 0.1 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="pelvis_r" pos="0 -0.030 -0.024">
        <joint name="hip_roll_r" axis="1 0 0" range="-0.35 0.35"/>
        <geom name="bracket_pelvis_r" class="bracket" fromto="0 0 0 0 -0.018 -0.008" mass="0.004"/>
        <geom name="servo_hip_r" class="servo" pos="0 -0.022 -0.008"/>
        <body name="thigh_r" pos="0 -0.022 -0.018">
          <joint name="hip_r" range="-1.0 1.6"/>
          <geom name="bracket_thigh_r" class="bracket" fromto="0 0 0 0 0 -0.05" mass="0.005"/>
          <geom name="servo_knee_r" class="servo" pos="0 0.005 -0.04"/>
          <body name="shank_r" pos="0 0 -0.05">
            <joint name="knee_r" range="-1.8 0.6"/>
            <geom name="bracket_shank_r" class="bracket" fromto="0 0 0 0 0 -0.05" mass="0.005"/>
            <geom name="servo_ankle_r" class="servo" pos="0 0.005 -0.032"/>
            <body name="ankle_r" pos="0 0 -0.05">
              <joint name="ankle_r" range="-0.5 1.1"/>
              <geom name="servo_ankle_roll_r" class="servo" pos="0 0 -0.008"/>
              <body name="foot_r" pos="0 0 -0.022">
                <joint name="ankle_roll_r" axis="1 0 0" range="-0.35 0.35"/>
                <geom name="foot_r" type="box" pos="0.012 0 -0.012" size="0.045 0.025 0.002" mass="0.010" rgba="0.9 0.4 0.1 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
