<!-- Frog of the thesis (chapter 5; docs/thesis.md section 4): a chain of five bodies, b1 the hind
     lower limb, b2 the hind upper limb, b3 the trunk, b4 the fore upper limb, b5 the fore lower
     limb. Units: metres, kilograms, radians. x forward, z up. Each segment is a capsule along its
     body's +x, joint to joint. Hinges about +y: a positive angle turns the next segment clockwise
     in a side view facing +x. The root (slide x, slide z, hinge y) sits at the tip of b1.
     Zero angles (euler offsets of b2..b4, and b5's capsule tilted 0.5 rad up in its frame; added
     for evolution, docs/bodies.md): the middle of every joint range is the standing crouch, so
     a unit at rest (signal 0, docs/joint_map.md) holds the frog up instead of folding it onto b2. -->
<mujoco model="frog">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" axis="0 1 0" armature="0.002" damping="0.01" limited="true"/>
    <geom type="capsule" size="0.025"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="b1">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0"/>
      <geom name="b1" fromto="0 0 0 0.25 0 0" mass="0.10"/>
      <body name="b2" pos="0.25 0 0" euler="0 0.5 0">
        <joint name="b1_b2" range="-2.5 -0.1"/>
        <geom name="b2" fromto="0 0 0 0.25 0 0" mass="0.15"/>
        <body name="b3" pos="0.25 0 0" euler="0 0.6 0">
          <joint name="b2_b3" range="-0.5 1.3"/>
          <geom name="b3" fromto="0 0 0 0.50 0 0" size="0.06" mass="1.00"/>
          <body name="b4" pos="0.50 0 0" euler="0 0.6 0">
            <joint name="b3_b4" range="-0.5 1.3"/>
            <geom name="b4" fromto="0 0 0 0.25 0 0" mass="0.15"/>
            <body name="b5" pos="0.25 0 0">
              <joint name="b4_b5" range="0.1 2.5"/>
              <geom name="b5" fromto="0 0 0 0.219396 0 0.119856" mass="0.10"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="b1_b2" joint="b1_b2" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="-2.5 -0.1"/>
    <position name="b2_b3" joint="b2_b3" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="-0.5 1.3"/>
    <position name="b3_b4" joint="b3_b4" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="-0.5 1.3"/>
    <position name="b4_b5" joint="b4_b5" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="0.1 2.5"/>
  </actuator>
</mujoco>
