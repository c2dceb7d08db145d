<!-- Luxo-2, the lamp of the thesis (chapter 5; docs/thesis.md section 4): four bodies bottom to top,
     b1 the base (the one foot), b2 and b3 the arms, b4 the head welded to b3. Units: metres,
     kilograms, radians. x forward, z up, hinges about +y (a positive angle tips the next arm's
     top toward +x). The base is a capsule along x centred on the root; b2 stands on the base's
     centre perpendicular to it at angle 0, b3 continues b2 at angle 0, and the head points along
     b3's +x (a lamp shade at right angles to the arm). -->
<mujoco model="luxo2">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" axis="0 1 0" armature="0.002" damping="0.01" limited="true"/>
    <geom type="capsule" size="0.04"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="b1">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0"/>
      <geom name="b1" fromto="-0.9 0 0 0.9 0 0" size="0.05" mass="0.087"/>
      <body name="b2">
        <joint name="b1_b2" range="-1.3 1.3"/>
        <geom name="b2" fromto="0 0 0 0 0 1.2" mass="0.170"/>
        <body name="b3" pos="0 0 1.2">
          <joint name="b2_b3" range="-2.6 0.0"/>
          <geom name="b3" fromto="0 0 0 0 0 1.2" mass="0.500"/>
          <body name="b4" pos="0 0 1.2">
            <geom name="b4" fromto="0 0 0 0.3 0 0" size="0.08" mass="0.020"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="b1_b2" joint="b1_b2" kp="100" kv="3" forcerange="-20 20" ctrlrange="-1.3 1.3"/>
    <position name="b2_b3" joint="b2_b3" kp="100" kv="3" forcerange="-20 20" ctrlrange="-2.6 0.0"/>
  </actuator>
</mujoco>
