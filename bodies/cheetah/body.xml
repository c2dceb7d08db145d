<!-- Cheetah of the thesis (chapter 5; docs/thesis.md section 4): a chain of seven bodies, b1 the
     hind foot to b7 the fore foot, with a head welded to b5. Units: metres, kilograms, radians.
     x forward, z up. Each chain segment is a capsule along its body's +x, joint to joint, 0.60 m.
     The chain hinges turn about -y, so a positive angle turns the next segment counterclockwise
     in a side view facing +x, and the table's negative limits curl the chain over the back.
     The root (slide x, slide z, hinge y) sits at the tip of b1. -->
<mujoco model="cheetah">
  <compiler angle="radian"/>
  <default>
    <joint type="hinge" axis="0 -1 0" armature="0.002" damping="0.01" limited="true"/>
    <geom type="capsule" size="0.03"/>
    <position ctrllimited="true" forcelimited="true"/>
  </default>
  <worldbody>
    <body name="b1">
      <joint name="root_x" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="root_z" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" limited="false" armature="0" damping="0"/>
      <geom name="b1" fromto="0 0 0 0.6 0 0" mass="0.06"/>
      <body name="b2" pos="0.6 0 0">
        <joint name="b1_b2" range="-2.2 0"/>
        <geom name="b2" fromto="0 0 0 0.6 0 0" mass="0.07"/>
        <body name="b3" pos="0.6 0 0">
          <joint name="b2_b3" range="-1.0 0"/>
          <geom name="b3" fromto="0 0 0 0.6 0 0" mass="0.15"/>
          <body name="b4" pos="0.6 0 0">
            <joint name="b3_b4" range="-0.7 0"/>
            <geom name="b4" fromto="0 0 0 0.6 0 0" mass="0.15"/>
            <body name="b5" pos="0.6 0 0">
              <joint name="b4_b5" range="-0.7 -0.2"/>
              <geom name="b5" fromto="0 0 0 0.6 0 0" mass="0.15"/>
              <!-- the head: welded to b5 (no joint), pointing 0.9 rad above b5's axis -->
              <body name="head" pos="0.6 0 0" euler="0 -0.9 0">
                <geom name="head" fromto="0 0 0 0.2 0 0" size="0.05" mass="0.10"/>
              </body>
              <body name="b6" pos="0.6 0 0">
                <joint name="b5_b6" range="-2.0 0"/>
                <geom name="b6" fromto="0 0 0 0.6 0 0" mass="0.15"/>
                <body name="b7" pos="0.6 0 0">
                  <joint name="b6_b7" range="0 2.0"/>
                  <geom name="b7" fromto="0 0 0 0.6 0 0" mass="0.10"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="b1_b2" joint="b1_b2" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="-2.2 0"/>
    <position name="b2_b3" joint="b2_b3" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="-1.0 0"/>
    <position name="b3_b4" joint="b3_b4" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="-0.7 0"/>
    <position name="b4_b5" joint="b4_b5" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="-0.7 -0.2"/>
    <position name="b5_b6" joint="b5_b6" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="-2.0 0"/>
    <position name="b6_b7" joint="b6_b7" kp="60" kv="1.5" forcerange="-10 10" ctrlrange="0 2.0"/>
  </actuator>
</mujoco>
