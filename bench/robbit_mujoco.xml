<!--
  Robbit for MuJoCo: the speed peer of bench_physics.py (MuJoCo is a bench-only dependency).

  The same rigid bodies as robbit_sim (paper Table I, RobotParams defaults): a disc of radius
  0.2 m whose centre of mass sits a = 0.1 m below its centre, body mass 0.974 kg and inertia
  3e-3 kg m^2 about the CoM; a flywheel of 0.431 kg and 1.5e-3 kg m^2 on a hinge at the CoM,
  driven by a motor (torque on the flywheel, reaction on the body); planar (slide x, slide z,
  hinge about y); friction 1; ground plane; dt 2e-4 s, semi-implicit Euler.

  How it differs from robbit_sim (compare speed, not trajectories):
  - soft contact: MuJoCo's constraint solver lets the disc sink by a small penetration with a
    spring-damper reference (solref) and regularised friction cone (pyramidal by default), so
    stance is a stiff, slightly bouncy contact instead of our exact, inelastic (epsilon = 0)
    velocity-level impulse with exact Coulomb friction; rolling slips by a tiny creep and
    take-off/touchdown instants shift by a few steps;
  - no brake: the lock (our exact bilateral constraint theta_dot+ = 0) is not modelled; the
    bench drives the motor with a constant torque (the rocking-stance load of our one-robot
    figure) and compares time per step;
  - the disc is a cylinder geom (MuJoCo has no 2-D disc); its axis is the y axis, and the
    planar joints keep it upright.
-->
<mujoco model="robbit">
  <option timestep="2e-4" integrator="Euler" gravity="0 0 -9.81"/>
  <default>
    <geom friction="1 0.005 0.0001"/>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 1"/>
    <body name="disc" pos="0 0 0.2">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="phi" type="hinge" axis="0 1 0"/>
      <geom name="disc" type="cylinder" size="0.2 0.02" euler="90 0 0" mass="0"/>
      <inertial pos="0 0 -0.1" mass="0.974" diaginertia="0.003 0.003 0.003"/>
      <body name="flywheel" pos="0 0 -0.1">
        <joint name="theta" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.431" diaginertia="0.0015 0.0015 0.0015"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor" joint="theta" gear="1" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
