<mujoco model="WalkerHopper">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.002"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="1" condim="1" contype="1" margin="0.001" rgba="0.8 0.6 0.4 1" solimp=".8 .8 .01" solref=".02 1"/>
  </default>
  <worldbody>
    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true" pos="0 0 1.3" specular=".1 .1 .1"/>
    <geom name="floor" type="plane" pos="0 0 0" size="20 20 .125" conaffinity="1" condim="3" rgba="0.8 0.9 0.8 1"/>
    <body name="torso" pos="0 0 1.25">
      <joint name="rootx" pos="0 0 -1.25" axis="1 0 0" type="slide" armature="0" damping="0" limited="false" stiffness="0"/>
      <joint name="rootz" pos="0 0 -1.25" axis="0 0 1" type="slide" ref="1.25" armature="0" damping="0" limited="false" stiffness="0"/>
      <joint name="rooty" pos="0 0 0" axis="0 1 0" type="hinge" armature="0" damping="0" limited="false" stiffness="0"/>
      <geom name="torso_geom" type="capsule" fromto="0 0 0.2 0 0 -0.2" size="0.05" friction="0.9"/>
      <body name="thigh_1" pos="0 0 -0.2">
        <joint name="thighjoint_1" pos="0 0 0" axis="0 -1 0" type="hinge" range="-50 50"/>
        <geom name="thighgeom_1" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.05" friction="0.9"/>
        <body name="leg_1" pos="0 0 -0.7">
          <joint name="legjoint_1" pos="0 0 0.25" axis="0 -1 0" type="hinge" range="-150 0"/>
          <geom name="leggeom_1" type="capsule" fromto="0 0 0.25 0 0 -0.25" size="0.04" friction="0.9"/>
          <body name="foot_1" pos="0.13 0 -0.25">
            <joint name="footjoint_1" pos="-0.13 0 0" axis="0 -1 0" type="hinge" range="-45 45"/>
            <geom name="footgeom_1" type="capsule" fromto="-0.26 0 0 0.13 0 0" size="0.06" friction="2.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="thighjoint_1" joint="thighjoint_1" ctrllimited="true" ctrlrange="-1 1" gear="200"/>
    <motor name="legjoint_1" joint="legjoint_1" ctrllimited="true" ctrlrange="-1 1" gear="200"/>
    <motor name="footjoint_1" joint="footjoint_1" ctrllimited="true" ctrlrange="-1 1" gear="200"/>
  </actuator>
</mujoco>
