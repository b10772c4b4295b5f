<?xml version="1.0"?>
<!-- Franka Emika Panda with the Franka Hand. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision shapes are primitives from the vendor datasheets. -->
<robot name="panda">
  <link name="link0">
    <collision><origin xyz="0 0 0.1665" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.333"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><origin xyz="0 -0.158 0" rpy="1.5707963267949 0 0"/><geometry><cylinder radius="0.06" length="0.316"/></geometry></collision>
  </link>
  <link name="link3">
    <collision><origin xyz="0.04125 0 0" rpy="-0 1.5707963267949 -0"/><geometry><cylinder radius="0.055" length="0.0825"/></geometry></collision>
  </link>
  <link name="link4">
    <collision><origin xyz="-0.04125 0.192 0" rpy="-1.5707963267949 -0.21162680876563 0.21162680876563"/><geometry><cylinder radius="0.055" length="0.392762333"/></geometry></collision>
  </link>
  <link name="link5">
    <collision><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="link6">
    <collision><origin xyz="0.044 0 0" rpy="-0 1.5707963267949 -0"/><geometry><cylinder radius="0.05" length="0.088"/></geometry></collision>
  </link>
  <link name="link7">
    <collision><origin xyz="0 0 0.0535" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.107"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute"><parent link="link0"/><child link="link1"/><origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 nan 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0 -0.316 0" rpy="1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="0.0825 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="-0.0825 0.384 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/></joint>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/><origin xyz="0.088 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 nan 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="link7"/><child link="flange"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <link name="gripper"><collision><origin xyz="0 0 0.0325"/><geometry><box size="0.2 0.06 0.065"/></geometry></collision></link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0" rpy="0 0 -0.785398163397448"/></joint>
  <link name="left_finger"><collision><origin xyz="0 0 0.0275"/><geometry><box size="0.012 0.022 0.055"/></geometry></collision></link>
  <joint name="left_finger_joint" type="fixed"><parent link="gripper"/><child link="left_finger"/><origin xyz="0.046 0 0.0584"/></joint>
  <link name="right_finger"><collision><origin xyz="0 0 0.0275"/><geometry><box size="0.012 0.022 0.055"/></geometry></collision></link>
  <joint name="right_finger_joint" type="fixed"><parent link="gripper"/><child link="right_finger"/><origin xyz="-0.046 0 0.0584"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="gripper"/><child link="tcp"/><origin xyz="0 0 0.1034"/></joint>
</robot>
