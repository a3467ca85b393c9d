<!--
  Zoë on a heightfield. The heightfield's grid and extent are set by the
  environment (through MjSpec) before compiling, and its heights are rewritten
  in place in model.hfield_data at every reset.
-->
<mujoco model="zoe scene">
  <include file="zoe.xml"/>

  <!-- dt 0.002 s with implicitfast: chosen by measurement (README) -->
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>

  <visual>
    <headlight diffuse="0.3 0.3 0.3" ambient="0.25 0.25 0.25" specular="0 0 0"/>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.5 0.6 0.75" rgb2="0.9 0.85 0.75" width="512" height="512"/>
    <texture name="ground" type="2d" builtin="checker" rgb1="0.72 0.6 0.45" rgb2="0.66 0.54 0.4"
             width="512" height="512"/>
    <material name="ground" texture="ground" texrepeat="40 40" reflectance="0"/>
    <!-- size: half-extent x, half-extent y, height range, base depth (m); heights in [0, 1] x size[2] -->
    <hfield name="terrain" nrow="201" ncol="401" size="20 10 1 0.5"/>
  </asset>

  <worldbody>
    <light pos="0 0 10" dir="0.6 -0.3 -0.6" directional="true" castshadow="false" diffuse="0.7 0.7 0.7"/>
    <!-- friction 1.0 as on the wheels: MuJoCo combines two geoms' friction by the maximum -->
    <geom name="terrain" type="hfield" hfield="terrain" material="ground" contype="1" conaffinity="1"
          condim="3" friction="1.0 0.005 0.0001"/>
  </worldbody>
</mujoco>
