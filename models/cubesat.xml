<!--
  citlalli 3U CubeSat.

  Frames (docs/conventions.md): MuJoCo's world frame is the inertial frame i (ICRF/J2000).
  The free body "bus" is the body frame b: origin at the geometric centre of the 3U
  structure, axes along its edges, +Z along the long (0.34 m) axis.

  Mass layout (about 4.0 kg): aluminium rails and end plates, four body-mounted solar panels,
  EPS + battery pack, OBC/ADCS stack, a wheel module with four rotors in a pyramid, the
  payload optics, the star tracker on the -Y face, a radio and harness. MuJoCo composes the bus
  inertia from these geoms (inertiafromgeom); citlalli.sim.model can override mass, inertia
  and centre of mass, and switch to three orthogonal wheels.

  Reaction wheels: rotors are child bodies on hinge joints along their local +Z (the spin
  axis), driven by motor actuators whose control is the motor torque in N m. Values are of the
  1 mN m, ~10 mN m s, 6000 rpm CubeSat wheel class (e.g. Rocket Lab/Sinclair RW-0.01:
  1 mN m, 10 mN m s). Viscous bearing friction is the joints' damping; Coulomb friction is
  applied by citlalli.sim.wheels.

  Pyramid: spin axes at azimuth 45 + 90 k deg, 54.7356 deg from +Z (tan^2 = 2), so that
  sum(a a^T) = (4/3) I: the momentum envelope is isotropic.

  Star tracker: MuJoCo cameras look along their -Z with +Y up. This one looks out of the -Y
  face (boresight -Y_b); its OpenCV frame c has x_c = +X_b, y_c = +Z_b, z_c = -Y_b.
-->
<mujoco model="cubesat_3u">
  <compiler angle="degree" inertiafromgeom="auto"/>
  <!-- Wheel Coulomb friction is a torque between rotor and bus applied by citlalli.sim.wheels;
       a seized bearing is a frictionloss constraint. For it, a tight solver tolerance and no
       warm start keep MuJoCo's constraint solution exact, so the constraint forces stay
       internal and the total angular momentum is conserved (measured: with the defaults |H|
       drifts by 5e-5 relative over an hour, and an applied torque's tau*T is off by 4e-7). -->
  <option timestep="0.005" integrator="RK4" gravity="0 0 0" density="0" viscosity="0" tolerance="1e-13" iterations="200">
    <flag contact="disable" gravity="disable" warmstart="disable"/>
  </option>

  <default>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>
    <joint type="hinge" axis="0 0 1" damping="1e-8" frictionloss="0" armature="0"/>
    <motor ctrllimited="true" ctrlrange="-0.001 0.001" gear="1"/>
  </default>

  <worldbody>
    <body name="bus" pos="0 0 0">
      <freejoint name="bus_free"/>
      <!-- structure: four corner rails and two end plates -->
      <geom name="rail_pp" type="box" size="0.00425 0.00425 0.17" pos="0.04575 0.04575 0" mass="0.06"/>
      <geom name="rail_mp" type="box" size="0.00425 0.00425 0.17" pos="-0.04575 0.04575 0" mass="0.06"/>
      <geom name="rail_mm" type="box" size="0.00425 0.00425 0.17" pos="-0.04575 -0.04575 0" mass="0.06"/>
      <geom name="rail_pm" type="box" size="0.00425 0.00425 0.17" pos="0.04575 -0.04575 0" mass="0.06"/>
      <geom name="plate_top" type="box" size="0.05 0.05 0.002" pos="0 0 0.168" mass="0.05"/>
      <geom name="plate_bottom" type="box" size="0.05 0.05 0.002" pos="0 0 -0.168" mass="0.05"/>
      <!-- body-mounted solar panels -->
      <geom name="panel_px" type="box" size="0.001 0.05 0.17" pos="0.049 0 0" mass="0.12" rgba="0.1 0.15 0.4 1"/>
      <geom name="panel_mx" type="box" size="0.001 0.05 0.17" pos="-0.049 0 0" mass="0.12" rgba="0.1 0.15 0.4 1"/>
      <geom name="panel_py" type="box" size="0.05 0.001 0.17" pos="0 0.049 0" mass="0.12" rgba="0.1 0.15 0.4 1"/>
      <geom name="panel_my" type="box" size="0.05 0.001 0.17" pos="0 -0.049 0" mass="0.12" rgba="0.1 0.15 0.4 1"/>
      <!-- avionics -->
      <geom name="eps_battery" type="box" size="0.045 0.045 0.018" pos="0 0 -0.135" mass="0.40"/>
      <geom name="obc_adcs" type="box" size="0.045 0.045 0.02" pos="0 0 -0.085" mass="0.30"/>
      <geom name="wheel_module" type="box" size="0.045 0.045 0.022" pos="0 0 0" mass="0.44"/>
      <geom name="radio" type="box" size="0.045 0.045 0.008" pos="0 0 0.150" mass="0.15"/>
      <geom name="harness" type="box" size="0.04 0.04 0.16" pos="0 0 0" mass="0.25"/>
      <!-- payload optics and star tracker -->
      <geom name="payload" type="cylinder" size="0.04 0.055" pos="0 0 0.085" mass="1.20"/>
      <geom name="star_tracker_body" type="box" size="0.025 0.02 0.025" pos="0 -0.025 0.08" mass="0.20"/>

      <camera name="star_tracker" pos="0 -0.05 0.08" xyaxes="1 0 0 0 0 -1" fovy="10" resolution="1024 1024"/>
      <site name="imu" pos="0.02 0.02 -0.085" size="0.005"/>

      <body name="wheel_1" pos="0.025 0.025 0" zaxis="0.577350 0.577350 0.577350">
        <joint name="wheel_1"/>
        <inertial pos="0 0 0" mass="0.06" diaginertia="9e-6 9e-6 1.6e-5"/>
        <geom type="cylinder" size="0.02 0.006" mass="0" rgba="0.8 0.5 0.2 1"/>
      </body>
      <body name="wheel_2" pos="-0.025 0.025 0" zaxis="-0.577350 0.577350 0.577350">
        <joint name="wheel_2"/>
        <inertial pos="0 0 0" mass="0.06" diaginertia="9e-6 9e-6 1.6e-5"/>
        <geom type="cylinder" size="0.02 0.006" mass="0" rgba="0.8 0.5 0.2 1"/>
      </body>
      <body name="wheel_3" pos="-0.025 -0.025 0" zaxis="-0.577350 -0.577350 0.577350">
        <joint name="wheel_3"/>
        <inertial pos="0 0 0" mass="0.06" diaginertia="9e-6 9e-6 1.6e-5"/>
        <geom type="cylinder" size="0.02 0.006" mass="0" rgba="0.8 0.5 0.2 1"/>
      </body>
      <body name="wheel_4" pos="0.025 -0.025 0" zaxis="0.577350 -0.577350 0.577350">
        <joint name="wheel_4"/>
        <inertial pos="0 0 0" mass="0.06" diaginertia="9e-6 9e-6 1.6e-5"/>
        <geom type="cylinder" size="0.02 0.006" mass="0" rgba="0.8 0.5 0.2 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="wheel_1" joint="wheel_1"/>
    <motor name="wheel_2" joint="wheel_2"/>
    <motor name="wheel_3" joint="wheel_3"/>
    <motor name="wheel_4" joint="wheel_4"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
  </sensor>
</mujoco>
