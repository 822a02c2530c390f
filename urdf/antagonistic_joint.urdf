<?xml version="1.0"?>
<!--
  The antagonistic tendon joint of paper 000 (Wimboeck, Ott, Hirzinger), Sec. V, Table II:
  one revolute link joint with inertia M = 1 kg m^2 about its axis. The tendons and motors are
  in config/robots/antagonistic_joint.yaml.

  Gravity-free by construction: the joint axis is the world z axis, parallel to gravity, and the
  centre of mass lies on the axis, so g(q) = 0 for every q (the paper's model has no gravity).
-->
<robot name="antagonistic_joint">
  <link name="base"/>
  <link name="link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <!-- izz is the inertia about the joint axis (the centre of mass is on it). -->
      <inertia ixx="1.0" ixy="0.0" ixz="0.0" iyy="1.0" iyz="0.0" izz="1.0"/>
    </inertial>
  </link>
  <joint name="joint" type="revolute">
    <parent link="base"/>
    <child link="link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="100.0" velocity="10.0"/>
  </joint>
</robot>
