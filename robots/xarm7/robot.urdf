<?xml version="1.0"?>
<!-- UFACTORY xArm7 with the xArm gripper. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision shapes are primitives from the vendor datasheets. -->
<robot name="xarm7">
  <link name="link_base">
    <collision><origin xyz="0 0 0.1335" rpy="0 0 0"/><geometry><cylinder radius="0.065" length="0.267"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><origin xyz="0 -0.1465 0" rpy="1.5707963267949 0 0"/><geometry><cylinder radius="0.06" length="0.293"/></geometry></collision>
  </link>
  <link name="link3">
    <collision><origin xyz="0.02625 0 0" rpy="-0 1.5707963267949 -0"/><geometry><cylinder radius="0.05" length="0.0525"/></geometry></collision>
  </link>
  <link name="link4">
    <collision><origin xyz="0.03875 -0.17125 0" rpy="1.5707963267949 0.222529930549338 0.222529930549338"/><geometry><cylinder radius="0.05" length="0.351158796"/></geometry></collision>
  </link>
  <link name="link5">
    <collision><geometry><sphere radius="0.045"/></geometry></collision>
  </link>
  <link name="link6">
    <collision><origin xyz="0.038 0.0485 0" rpy="-1.5707963267949 0.664601872688903 -0.664601872688903"/><geometry><cylinder radius="0.045" length="0.123227432"/></geometry></collision>
  </link>
  <link name="link7">
    <collision><geometry><sphere radius="0.04"/></geometry></collision>
  </link>
  <joint name="joint1" type="revolute"><parent link="link_base"/><child link="link1"/><origin xyz="0 0 0.267" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="50" velocity="3.14"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.059" upper="2.0944" effort="50" velocity="3.14"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0 -0.293 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="30" velocity="3.14"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="0.0525 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-0.19198" upper="3.927" effort="30" velocity="3.14"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="0.0775 -0.3425 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="30" velocity="3.14"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-1.69297" upper="3.14159" effort="20" velocity="3.14"/></joint>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/><origin xyz="0.076 0.097 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="20" velocity="3.14"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="link7"/><child link="flange"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="gripper"><collision><origin xyz="0 0 0.055"/><geometry><box size="0.09 0.06 0.11"/></geometry></collision></link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0" rpy="0 0 3.14159265358979"/></joint>
  <link name="left_finger"><collision><origin xyz="0 0 0.036"/><geometry><box size="0.012 0.022 0.072"/></geometry></collision></link>
  <joint name="left_finger_joint" type="fixed"><parent link="gripper"/><child link="left_finger"/><origin xyz="0.0485 0 0.11"/></joint>
  <link name="right_finger"><collision><origin xyz="0 0 0.036"/><geometry><box size="0.012 0.022 0.072"/></geometry></collision></link>
  <joint name="right_finger_joint" type="fixed"><parent link="gripper"/><child link="right_finger"/><origin xyz="-0.0485 0 0.11"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="gripper"/><child link="tcp"/><origin xyz="0 0 0.172"/></joint>
</robot>
