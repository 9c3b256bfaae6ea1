<mujoco model="SnakeFive">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option density="4000" integrator="RK4" timestep="0.01" viscosity="0.1">
    <flag contact="disable"/>
  </option>
  <default>
    <geom conaffinity="0" condim="1" contype="0" rgba="0.8 0.6 0.4 1"/>
    <joint armature="0.1"/>
  </default>
  <worldbody>
    <light cutoff="100" diffuse="1 1 1" dir="0 0 -1.3" directional="true" pos="0 0 1.3" specular=".1 .1 .1"/>
    <geom name="floor" type="plane" pos="0 0 -0.1" size="40 40 0.1" rgba="0.8 0.9 0.8 1"/>
    <body name="podBody_1" pos="0 0 0">
      <geom name="podGeom_1" type="capsule" density="1000" fromto="0 0 0 -1 0 0" size="0.1"/>
      <joint name="slider1" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="slider2" type="slide" pos="0 0 0" axis="0 1 0"/>
      <joint name="rot_1" type="hinge" pos="0 0 0" axis="0 0 1"/>
      <site name="tip" pos="0 0 0" size="0.02"/>
      <body name="podBody_2" pos="-1 0 0">
        <geom name="podGeom_2" type="capsule" density="1000" fromto="0 0 0 -1 0 0" size="0.1"/>
        <joint name="rot_2" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-100 100"/>
        <body name="podBody_3" pos="-1 0 0">
          <geom name="podGeom_3" type="capsule" density="1000" fromto="0 0 0 -1 0 0" size="0.1"/>
          <joint name="rot_3" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-100 100"/>
          <body name="podBody_4" pos="-1 0 0">
            <geom name="podGeom_4" type="capsule" density="1000" fromto="0 0 0 -1 0 0" size="0.1"/>
            <joint name="rot_4" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-100 100"/>
            <body name="podBody_5" pos="-1 0 0">
              <geom name="podGeom_5" type="capsule" density="1000" fromto="0 0 0 -1 0 0" size="0.1"/>
              <joint name="rot_5" type="hinge" pos="0 0 0" axis="0 0 1" limited="true" range="-100 100"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="rot_2" joint="rot_2" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="rot_3" joint="rot_3" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="rot_4" joint="rot_4" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
    <motor name="rot_5" joint="rot_5" ctrllimited="true" ctrlrange="-1 1" gear="150"/>
  </actuator>
</mujoco>
