<!--
  PUMA 560, standard Denavit-Hartenberg, the consensus parameter set (Corke & Armstrong-Helouvry,
  ICRA 1994; Armstrong, Khatib & Burdick 1986), SI units.  Independent implementation of the same
  set: afismc/beliefs/puma560.py (recursive Newton-Euler from the DH table); the tests check this
  model's M(q), bias forces and gravity against it.

    j   d (m)     a (m)    alpha    m (kg)  centre of mass r in frame j (m)   Ixx, Iyy, Izz (kg m^2)
    1   0         0        +pi/2    0       0, 0, 0                           0, 0.35, 0
    2   0         0.4318   0        17.4    -0.3638, 0.006, 0.2275            0.13, 0.524, 0.539
    3   0.15005   0.0203   -pi/2    4.8     -0.0203, -0.0141, 0.070           0.066, 0.086, 0.0125
    4   0.4318    0        +pi/2    0.82    0, 0.019, 0                       1.8e-3, 1.3e-3, 1.8e-3
    5   0         0        -pi/2    0.34    0, 0, 0                           0.3e-3, 0.4e-3, 0.3e-3
    6   0         0        0        0.09    0, 0, 0.032                       0.15e-3, 0.15e-3, 0.04e-3

  Frames.  Body "linkJ" is frame {J-1} turned by theta_J about its z axis, so joint J is a hinge
  about the body's z axis at its origin and the DH transform Tz(d_J) Tx(a_J) Rx(alpha_J) places
  the next body: pos = (a_J, 0, d_J), quat = Rx(alpha_J).  Link J's centre of mass and inertia,
  given in frame {J}, are placed the same way (inertial pos = (a_J, 0, d_J) + Rx(alpha_J) r_J,
  quat = Rx(alpha_J)).  theta = 0 is the DH zero pose (arm straight out along x, forearm up).
  Frame 0 is the base at the shoulder height of the pedestal (0.6718 m above the floor); gravity
  is -z (9.81 m/s^2).

  Inertias made valid without changing the dynamics (no balanceinertia):
  * link 1 (m = 0, I = 0, 0.35, 0): it only turns about z0 = y1, with its centre of mass on that
    axis, so only Iyy enters.  Here m = 1e-3 kg and Ixx = Izz = 0.18 kg m^2 (any values give the
    same motion).
  * link 3 (0.066, 0.086, 0.0125) breaks the triangle inequality (Ixx + Izz < Iyy).  A rotational
    inertia k (1 - z2 z2^T), symmetric about the joint-3 axis z2 and zero along it, contributes
    the same kinetic energy on link 2 as on link 3 (omega3 = omega2 + dtheta3 z2, and it
    annihilates z2), so it moves from link 2 to link 3 exactly: with k = 0.005 kg m^2,
    link 2: (0.13 - k, 0.524 - k, 0.539) in frame-2 axes (z2 is its third axis),
    link 3: (0.066 + k, 0.086, 0.0125 + k) in frame-3 axes (z2 = -y3).
    The tests check M(q), bias and gravity against the consensus values to 1e-9.

  Motors (link side): armature = Jm G^2 (rotor inertia) and damping = B G^2 (viscous friction),
  both ON in this file; afismc.plant.PlantOptions can switch them off or change them.
    Jm G^2:  0.784030  2.324815  0.576873  0.190791  0.170706  0.194065  kg m^2
    B G^2:   5.801822  9.496869  3.980426  0.411645  0.427283  0.215823  N m s/rad
  (in full precision below, from Jm = 200e-6 / 33e-6 kg m^2, G = -62.6111, 107.815, -53.7063,
  76.0364, 71.923, 76.686 and B = 1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6 N m s/rad)
  Coulomb friction is off (frictionloss 0); it is a plant option.  Torque limits (link side, N m):
  97.6, 186.4, 89.4, 24.2, 20.1, 21.3 (the peak torques quoted with this parameter set).

  Tool point: site "tool" 0.1 m along z6 from the wrist centre (the flange is at the wrist centre
  since d6 = 0, so with joints 1-3 welded a point on z6 is needed for a Cartesian error).
  Joint ranges (Corke's qlim) are stored for checking weld poses; they are not enforced
  (limited = false), and contacts are disabled.
-->
<mujoco model="puma560">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag autoreset="disable" contact="disable" energy="enable"/>
  </option>

  <default>
    <joint type="hinge" axis="0 0 1" limited="false" frictionloss="0"/>
    <geom contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1"/>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <worldbody>
    <light name="key" pos="1.5 -1.5 2.5" dir="-1 1 -1.5"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.01" rgba="0.25 0.25 0.27 1"/>
    <geom name="pedestal" type="cylinder" fromto="0 0 0 0 0 0.55" size="0.1" rgba="0.35 0.35 0.38 1"/>
    <body name="base" pos="0 0 0.6718">
      <body name="link1">
        <joint name="j1" range="-2.7925 2.7925" armature="0.784029968642" damping="5.8018217679508"/>
        <inertial pos="0 0 0" quat="0.70710678 0.70710678 0 0" mass="1e-3" diaginertia="0.18 0.35 0.18"/>
        <geom name="link1_column" type="cylinder" fromto="0 0 -0.13 0 0 0" size="0.09" rgba="0.8 0.8 0.82 1"/>
        <geom name="link1_shoulder" type="cylinder" fromto="0 -0.1 0 0 0.1 0" size="0.08" rgba="0.8 0.8 0.82 1"/>
        <body name="link2" pos="0 0 0" quat="0.70710678 0.70710678 0 0">
          <joint name="j2" range="-3.9270 0.7854" armature="2.324814845" damping="9.496868641825"/>
          <inertial pos="0.068 0.006 0.2275" mass="17.4" diaginertia="0.125 0.519 0.539"/>
          <geom name="link2_arm" type="capsule" fromto="0 0 0.2 0.4318 0 0.2" size="0.065" rgba="0.35 0.55 0.85 1"/>
          <geom name="link2_hub" type="cylinder" fromto="0 0 0 0 0 0.22" size="0.075" rgba="0.35 0.55 0.85 1"/>
          <body name="link3" pos="0.4318 0 0">
            <joint name="j3" range="-0.7854 3.9270" armature="0.576873331938" damping="3.9804259903722"/>
            <inertial pos="0 0.070 0.16415" quat="0.70710678 -0.70710678 0 0" mass="4.8" diaginertia="0.071 0.086 0.0175"/>
            <geom name="link3_elbow" type="cylinder" fromto="0 0 0.05 0 0 0.21" size="0.06" rgba="0.85 0.55 0.35 1"/>
            <body name="link4" pos="0.0203 0 0.15005" quat="0.70710678 -0.70710678 0 0">
              <joint name="j4" range="-1.9199 2.9671" armature="0.19079062612368" damping="0.411645229697152"/>
              <inertial pos="0 0 0.4508" quat="0.70710678 0.70710678 0 0" mass="0.82" diaginertia="1.8e-3 1.3e-3 1.8e-3"/>
              <geom name="link4_forearm" type="capsule" fromto="0 0 0.05 0 0 0.40" size="0.04" rgba="0.85 0.55 0.35 1"/>
              <body name="link5" pos="0 0 0.4318" quat="0.70710678 0.70710678 0 0">
                <joint name="j5" range="-1.7453 1.7453" armature="0.170706291657" damping="0.4272830209354"/>
                <inertial pos="0 0 0" quat="0.70710678 -0.70710678 0 0" mass="0.34" diaginertia="0.3e-3 0.4e-3 0.3e-3"/>
                <geom name="link5_wrist" type="cylinder" fromto="0 0 -0.035 0 0 0.035" size="0.035" rgba="0.45 0.75 0.45 1"/>
                <body name="link6" pos="0 0 0" quat="0.70710678 -0.70710678 0 0">
                  <joint name="j6" range="-4.6426 4.6426" armature="0.194064505668" damping="0.2158232532732"/>
                  <inertial pos="0 0 0.032" mass="0.09" diaginertia="0.15e-3 0.15e-3 0.04e-3"/>
                  <geom name="link6_flange" type="cylinder" fromto="0 0 0.02 0 0 0.06" size="0.025" rgba="0.45 0.75 0.45 1"/>
                  <geom name="link6_tool" type="capsule" fromto="0 0 0.06 0 0 0.1" size="0.008" rgba="0.9 0.3 0.3 1"/>
                  <site name="tool" pos="0 0 0.1" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="m1" joint="j1" ctrlrange="-97.6 97.6"/>
    <motor name="m2" joint="j2" ctrlrange="-186.4 186.4"/>
    <motor name="m3" joint="j3" ctrlrange="-89.4 89.4"/>
    <motor name="m4" joint="j4" ctrlrange="-24.2 24.2"/>
    <motor name="m5" joint="j5" ctrlrange="-20.1 20.1"/>
    <motor name="m6" joint="j6" ctrlrange="-21.3 21.3"/>
  </actuator>
</mujoco>
