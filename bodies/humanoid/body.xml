<!-- Humanoid of the thesis (chapter 5; docs/thesis.md section 4): two legs joined at the waist.
     Six bodies, five hinges. Units: metres, kilograms, radians. x forward, z up, hinges about +y
     (a positive angle tips a body's +z axis toward +x: a knee flexes, a toe goes down).
     Each segment is a capsule whose axis runs joint to joint with the table's length.
     The loader (sim/body.py) adds the ground, the solver settings and the sensors. -->
<mujoco model="humanoid">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" axis="0 1 0" armature="0.01" damping="0.5" limited="true"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="thigh_l">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0"/>
      <geom name="thigh_l" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.06" mass="8.40"/>
      <body name="shank_l" pos="0 0 -0.45">
        <joint name="knee_l" range="0.1 2.5"/>
        <geom name="shank_l" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.045" mass="4.16"/>
        <body name="foot_l" pos="0 0 -0.40">
          <joint name="ankle_l" range="-0.9 0.5"/>
          <geom name="foot_l" type="capsule" fromto="-0.05 0 -0.04 0.20 0 -0.04" size="0.03" mass="1.20"/>
        </body>
      </body>
      <body name="thigh_r">
        <joint name="waist" range="-1.5 1.5"/>
        <geom name="thigh_r" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.06" mass="8.40"/>
        <body name="shank_r" pos="0 0 -0.45">
          <joint name="knee_r" range="0.1 2.5"/>
          <geom name="shank_r" type="capsule" fromto="0 0 0 0 0 -0.40" size="0.045" mass="4.16"/>
          <body name="foot_r" pos="0 0 -0.40">
            <joint name="ankle_r" range="-0.9 0.5"/>
            <geom name="foot_r" type="capsule" fromto="-0.05 0 -0.04 0.20 0 -0.04" size="0.03" mass="1.20"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <!-- PD muscles (thesis eq. 1.1): torque = kp (target - angle) - kv angular velocity, N m/rad
       and N m s/rad. Order = the manifest's oscillator order. -->
  <actuator>
    <position name="waist" joint="waist" kp="800" kv="40" forcerange="-300 300" ctrlrange="-1.5 1.5"/>
    <position name="knee_l" joint="knee_l" kp="800" kv="40" forcerange="-300 300" ctrlrange="0.1 2.5"/>
    <position name="knee_r" joint="knee_r" kp="800" kv="40" forcerange="-300 300" ctrlrange="0.1 2.5"/>
    <position name="ankle_l" joint="ankle_l" kp="400" kv="10" forcerange="-150 150" ctrlrange="-0.9 0.5"/>
    <position name="ankle_r" joint="ankle_r" kp="400" kv="10" forcerange="-150 150" ctrlrange="-0.9 0.5"/>
  </actuator>
</mujoco>
