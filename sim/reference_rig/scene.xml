<mujoco model="robodress_reference_scene">
  <include file="robot.xml"/>
  <option timestep="0.002" integrator="implicitfast" solver="CG" tolerance="1e-6"/>
  <statistic center="0.3 0 1.0" extent="1.2"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20" offwidth="1280" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.9 0.92 0.95" rgb2="0.6 0.65 0.7" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.8 0.8 0.8" rgb2="0.7 0.7 0.7" width="300" height="300"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2.5" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="floor" contype="0" conaffinity="0"/>
    <camera name="front" pos="1.6 -0.9 1.5" xyaxes="0.49 0.87 0 -0.3 0.17 0.94"/>
  </worldbody>
</mujoco>
