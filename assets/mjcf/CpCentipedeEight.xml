<mujoco model="CpCentipedeEight">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.01"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="0" condim="3" density="25" friction="1.5 0.1 0.1" margin="0.01" rgba="0.8 0.6 0.4 1"/>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.1 0.2 0.3" rgb2="0.2 0.3 0.4" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="40 40" reflectance="0.2"/>
  </asset>
  <worldbody>
    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true" pos="0 0 1.3" specular=".1 .1 .1"/>
    <geom name="floor" type="plane" pos="0 0 0" size="40 40 40" conaffinity="1" condim="3" material="grid" rgba="0.8 0.9 0.8 1"/>
    <body name="torso_0" pos="0 0 0.75">
      <joint name="root" type="free" pos="0 0 0" armature="0" damping="0" limited="false"/>
      <geom name="torsoGeom_0" type="sphere" pos="0 0 0" size="0.25" density="100"/>
      <body name="legbody_0" pos="0 -0.28 0">
        <joint name="lefthip_0" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
        <geom name="legGeom_0" type="capsule" fromto="0 0 0 0 -0.28 0" size="0.08"/>
        <body name="frontFoot_0" pos="0 -0.28 0">
          <joint name="ankle_0" type="hinge" pos="0 0 0" axis="1 0 0" range="30 100"/>
          <geom name="footGeom_0" type="capsule" fromto="0 0 0 0 -0.6 0" size="0.08"/>
        </body>
      </body>
      <body name="legbody_1" pos="0 0.28 0">
        <joint name="righthip_1" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
        <geom name="legGeom_1" type="capsule" fromto="0 0 0 0 0.28 0" size="0.08"/>
        <body name="frontFoot_1" pos="0 0.28 0">
          <joint name="ankle_1" type="hinge" pos="0 0 0" axis="-1 0 0" range="30 100"/>
          <geom name="footGeom_1" type="capsule" fromto="0 0 0 0 0.6 0" size="0.08"/>
        </body>
      </body>
      <body name="torso_1" pos="0.5 0 0">
        <joint name="body_1" type="hinge" pos="-0.25 0 0" axis="0 0 1" range="-20 20"/>
        <joint name="bodyupdown_1" type="hinge" pos="-0.25 0 0" axis="0 1 0" range="-10 30"/>
        <geom name="torsoGeom_1" type="sphere" pos="0 0 0" size="0.25" density="100"/>
        <body name="legbody_2" pos="0 -0.28 0">
          <joint name="lefthip_2" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
          <geom name="legGeom_2" type="capsule" fromto="0 0 0 0 -0.28 0" size="0.08"/>
          <body name="frontFoot_2" pos="0 -0.28 0">
            <joint name="ankle_2" type="hinge" pos="0 0 0" axis="1 0 0" range="30 100"/>
            <geom name="footGeom_2" type="capsule" fromto="0 0 0 0 -0.6 0" size="0.08"/>
          </body>
        </body>
        <body name="legbody_3" pos="0 0.28 0">
          <joint name="righthip_3" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
          <geom name="legGeom_3" type="capsule" fromto="0 0 0 0 0.28 0" size="0.08"/>
          <body name="frontFoot_3" pos="0 0.28 0">
            <joint name="ankle_3" type="hinge" pos="0 0 0" axis="-1 0 0" range="30 100"/>
            <geom name="footGeom_3" type="capsule" fromto="0 0 0 0 0.6 0" size="0.08"/>
          </body>
        </body>
        <body name="torso_2" pos="0.5 0 0">
          <joint name="body_2" type="hinge" pos="-0.25 0 0" axis="0 0 1" range="-20 20"/>
          <joint name="bodyupdown_2" type="hinge" pos="-0.25 0 0" axis="0 1 0" range="-10 30"/>
          <geom name="torsoGeom_2" type="sphere" pos="0 0 0" size="0.25" density="100"/>
          <body name="legbody_4" pos="0 -0.28 0">
            <joint name="lefthip_4" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
            <geom name="legGeom_4" type="capsule" fromto="0 0 0 0 -0.28 0" size="0.08"/>
            <body name="frontFoot_4" pos="0 -0.28 0">
              <joint name="ankle_4" type="hinge" pos="0 0 0" axis="1 0 0" range="30 100"/>
              <geom name="footGeom_4" type="capsule" fromto="0 0 0 0 -0.6 0" size="0.08"/>
            </body>
          </body>
          <body name="legbody_5" pos="0 0.28 0">
            <joint name="righthip_5" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
            <geom name="legGeom_5" type="capsule" fromto="0 0 0 0 0.28 0" size="0.08"/>
            <body name="frontFoot_5" pos="0 0.28 0">
              <joint name="ankle_5" type="hinge" pos="0 0 0" axis="-1 0 0" range="30 100"/>
              <geom name="footGeom_5" type="capsule" fromto="0 0 0 0 0.6 0" size="0.08"/>
            </body>
          </body>
          <body name="torso_3" pos="0.5 0 0">
            <joint name="body_3" type="hinge" pos="-0.25 0 0" axis="0 0 1" range="-20 20"/>
            <joint name="bodyupdown_3" type="hinge" pos="-0.25 0 0" axis="0 1 0" range="-10 30"/>
            <geom name="torsoGeom_3" type="sphere" pos="0 0 0" size="0.25" density="100"/>
            <body name="legbody_6" pos="0 -0.28 0">
              <joint name="lefthip_6" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
              <geom name="legGeom_6" type="capsule" fromto="0 0 0 0 -0.28 0" size="0.08"/>
              <body name="frontFoot_6" pos="0 -0.28 0">
                <joint name="ankle_6" type="hinge" pos="0 0 0" axis="1 0 0" range="30 100"/>
                <geom name="footGeom_6" type="capsule" fromto="0 0 0 0 -0.6 0" size="0.08"/>
              </body>
            </body>
            <body name="legbody_7" pos="0 0.28 0">
              <joint name="righthip_7" type="hinge" pos="0 0 0" axis="0 0 1" range="-40 40"/>
              <geom name="legGeom_7" type="capsule" fromto="0 0 0 0 0.28 0" size="0.08"/>
              <body name="frontFoot_7" pos="0 0.28 0">
                <joint name="ankle_7" type="hinge" pos="0 0 0" axis="-1 0 0" range="30 100"/>
                <geom name="footGeom_7" type="capsule" fromto="0 0 0 0 0.6 0" size="0.08"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="lefthip_2" joint="lefthip_2" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_2" joint="ankle_2" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="righthip_3" joint="righthip_3" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_3" joint="ankle_3" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="lefthip_4" joint="lefthip_4" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_4" joint="ankle_4" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="righthip_5" joint="righthip_5" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_5" joint="ankle_5" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="lefthip_6" joint="lefthip_6" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_6" joint="ankle_6" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="righthip_7" joint="righthip_7" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="ankle_7" joint="ankle_7" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="body_1" joint="body_1" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
    <motor name="bodyupdown_1" joint="bodyupdown_1" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
    <motor name="body_2" joint="body_2" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
    <motor name="bodyupdown_2" joint="bodyupdown_2" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
    <motor name="body_3" joint="body_3" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
    <motor name="bodyupdown_3" joint="bodyupdown_3" ctrllimited="true" ctrlrange="-1 1" gear="100"/>
  </actuator>
</mujoco>
