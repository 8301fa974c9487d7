<mujoco model="balance_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <statistic center="0 0 0.08" extent="0.35"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1=".55 .7 .85" rgb2=".15 .2 .3"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".7 .7 .7"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="200 200" reflectance="0"/>
    <material name="chassis" rgba="0.2 0.45 0.8 1"/>
    <material name="wheel" rgba="0.12 0.12 0.12 1"/>
  </asset>
  <default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0"/>
      <geom type="cylinder" size="0.0316 0.0185" euler="1.5707963 0 0"
            friction="0.9 0.005 0.0001" condim="3" solref="-4315.925766 -43.15925766"
            material="wheel"/>
      <velocity kv="0.1" forcerange="-10 10"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="20 20 0.1" material="grid"/>
    <camera name="side" pos="0 -0.75 0.1" xyaxes="1 0 0 0 0 1" fovy="30"/>
    <body name="chassis" pos="0 0 0.1111">
      <freejoint name="root"/>
      <inertial pos="0.0375 0 0" mass="0.388" diaginertia="0.0113 0.01094 0.00971"/>
      <geom name="chassis" type="box" size="0.0375 0.0875 0.0785" material="chassis"/>
      <site name="imu" pos="0 0 0" size="0.005"/>
      <site name="com_marker" pos="0.0375 0 0" size="0.006" rgba="1 0.3 0.1 1"/>
      <camera name="tracking" mode="trackcom" pos="0 -0.6 0.08" xyaxes="1 0 0 0 0 1"/>
      <body name="left_wheel" pos="-0.0135 0.0875 -0.0795">
        <joint name="left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.0377" diaginertia="9.6758e-05 6.8429e-05 9.6758e-05"/>
        <geom name="left_wheel" class="wheel"/>
      </body>
      <body name="right_wheel" pos="-0.016 -0.0875 -0.0795">
        <joint name="right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.0377" diaginertia="9.6758e-05 6.8429e-05 9.6758e-05"/>
        <geom name="right_wheel" class="wheel"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <velocity name="left_wheel" joint="left_wheel" class="wheel"/>
    <velocity name="right_wheel" joint="right_wheel" class="wheel"/>
  </actuator>
  <sensor>
    <framequat name="imu_orientation" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <jointvel name="left_wheel_speed" joint="left_wheel"/>
    <jointvel name="right_wheel_speed" joint="right_wheel"/>
  </sensor>
</mujoco>
