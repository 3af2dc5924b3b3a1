<!--
  Planar 3-link arm of Yitbark (2019), thesis Table 3.2 / Appendix 1.

  World frame: the arm moves in the vertical x-z plane, gravity along -z (9.81 m/s^2, the
  appendix's value: 4.905 = 9.81 x 0.5).  Joint axes are -y, so a positive angle turns the link
  counter-clockwise as seen from -y (x to the right, z up) and theta = 0 is horizontal:
  thesis coordinates (X, Y) of eqs. 3.11-3.12 are world (x, z).  theta1 is absolute, theta2 and
  theta3 are relative (DH, Table 3.1).

  Links: L = 0.2 m, m = 1 kg, centre of mass lc = 0.1 m on the link axis, inertia 0.5 kg m^2
  about the joint normal (body y) at the centre of mass.  Only Iyy enters the planar dynamics;
  Ixx and Izz are set to 0.3 kg m^2 so that the tensor satisfies the triangle inequality.

  Actuators: one torque motor per joint, gear 1, limit +/-50 N m (ctrlrange, enforced).
  Armature, damping and friction are zero here: they are plant options (afismc.plant.PlantOptions),
  applied with mujoco.MjSpec.  Contacts are disabled: the links never touch each other.
-->
<mujoco model="planar3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag autoreset="disable" contact="disable" energy="enable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 -1 0" armature="0" damping="0" frictionloss="0" limited="false"/>
    <geom type="capsule" contype="0" conaffinity="0" size="0.015" rgba="0.35 0.55 0.85 1"/>
    <motor gear="1" ctrlrange="-50 50" ctrllimited="true"/>
  </default>

  <worldbody>
    <light name="key" pos="0 -1.5 1.5" dir="0 1 -1"/>
    <geom name="base" type="cylinder" fromto="0 -0.03 0 0 0.03 0" size="0.03" rgba="0.3 0.3 0.3 1"/>
    <body name="link1" pos="0 0 0">
      <joint name="j1"/>
      <inertial pos="0.1 0 0" mass="1" diaginertia="0.3 0.5 0.3"/>
      <geom name="link1_geom" fromto="0 0 0 0.2 0 0"/>
      <body name="link2" pos="0.2 0 0">
        <joint name="j2"/>
        <inertial pos="0.1 0 0" mass="1" diaginertia="0.3 0.5 0.3"/>
        <geom name="link2_geom" fromto="0 0 0 0.2 0 0" rgba="0.85 0.55 0.35 1"/>
        <body name="link3" pos="0.2 0 0">
          <joint name="j3"/>
          <inertial pos="0.1 0 0" mass="1" diaginertia="0.3 0.5 0.3"/>
          <geom name="link3_geom" fromto="0 0 0 0.2 0 0" rgba="0.45 0.75 0.45 1"/>
          <site name="tip" pos="0.2 0 0" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="m1" joint="j1"/>
    <motor name="m2" joint="j2"/>
    <motor name="m3" joint="j3"/>
  </actuator>
</mujoco>
