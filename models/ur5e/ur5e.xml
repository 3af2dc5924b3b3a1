<!--
  UR5e (Universal Robots), six revolute joints, written for afismc from Universal Robots'
  published table "DH parameters for calculations of kinematics and dynamics" (standard DH: d, a,
  alpha; link masses and centres of mass in each link's DH frame).  UR publishes no inertia
  tensors: each link's is that of a solid cylinder of the geom's radius along the link's offset,
  about its centre of mass (an estimate, stated as such).  Nobody here wrote a dynamic model of
  it: the controllers' belief is MuJoCo's (belief = "mujoco") and Pinocchio is the oracle.

  Frames: body i's frame is DH frame i-1 turned by q_i about its z axis (the joint), so a child
  body sits at (a, 0, d) turned by alpha about x; the tool site is DH frame 6.  Primitive geoms
  (no meshes), contacts off, torque motors at UR's joint torque limits (150 N m for the base,
  shoulder and elbow, 28 N m for the wrist), no joint friction or armature (plant options).
-->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag autoreset="disable" contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 0 1" armature="0" damping="0" frictionloss="0" limited="false"/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.49 0.68 0.8 1"/>
  </default>
  <worldbody>
    <light name="key" pos="0 -2 2" dir="0 1 -1"/>
    <geom name="base" type="cylinder" fromto="0 0 -0.02 0 0 0" size="0.075" rgba="0.2 0.2 0.2 1"/>
        <body name="link1" pos="0 0 0">
            <joint name="j1"/>
            <inertial pos="0 -0.00193 0.13689" mass="3.761" fullinertia="0.0116611 0.0116611 0.0067698 0 0 0"/>
            <geom name="link1_geom" size="0.06" fromto="0 0 0 0 0 0.1625"/>
            <body name="link2" pos="0 0 0.1625" quat="0.707106781 0.707106781 0 0">
                <joint name="j2"/>
                <inertial pos="-0.2125 0 0.11336" mass="8.058" fullinertia="0.0117486 0.127164 0.127164 0 0 0"/>
                <geom name="link2_geom" size="0.054" fromto="0 0 0 -0.425 0 0"/>
                <body name="link3" pos="-0.425 0 0" quat="1 0 0 0">
                    <joint name="j3"/>
                    <inertial pos="-0.2422 0 0.0265" mass="2.846" fullinertia="0.0022768 0.0376196 0.0376196 0 0 0"/>
                    <geom name="link3_geom" size="0.04" fromto="0 0 0 -0.3922 0 0"/>
                    <body name="link4" pos="-0.3922 0 0" quat="1 0 0 0">
                        <joint name="j4"/>
                        <inertial pos="0 -0.01634 0.1315" mass="1.37" fullinertia="0.00244818 0.00244818 0.000839125 0 0 0"/>
                        <geom name="link4_geom" size="0.035" fromto="0 0 0 0 0 0.1333"/>
                        <body name="link5" pos="0 0 0.1333" quat="0.707106781 0.707106781 0 0">
                            <joint name="j5"/>
                            <inertial pos="0 0.01634 0.0979" mass="1.3" fullinertia="0.00195813 0.00195813 0.00079625 0 0 0"/>
                            <geom name="link5_geom" size="0.035" fromto="0 0 0 0 0 0.0997"/>
                            <body name="link6" pos="0 0 0.0997" quat="0.707106781 -0.707106781 0 0">
                                <joint name="j6"/>
                                <inertial pos="0 0 0.098441" mass="0.365" fullinertia="0.00053144 0.00053144 0.00018688 0 0 0"/>
                                <geom name="link6_geom" size="0.032" fromto="0 0 0 0 0 0.0996"/>
                                <site name="tool" pos="0 0 0.0996" size="0.01"/>
                            </body>
                        </body>
                    </body>
                </body>
            </body>
        </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1" ctrlrange="-150 150"/>
    <motor name="m2" joint="j2" ctrlrange="-150 150"/>
    <motor name="m3" joint="j3" ctrlrange="-150 150"/>
    <motor name="m4" joint="j4" ctrlrange="-28 28"/>
    <motor name="m5" joint="j5" ctrlrange="-28 28"/>
    <motor name="m6" joint="j6" ctrlrange="-28 28"/>
  </actuator>
</mujoco>
