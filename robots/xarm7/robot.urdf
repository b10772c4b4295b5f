<?xml version="1.0"?>
<!-- UFACTORY xArm7 with the xArm gripper. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision polytopes bounding the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of XArm7 + XArm7Gripper; robots/derive_shapes.py). -->
<robot name="xarm7">
  <link name="link_base">
    <collision><geometry><mesh filename="collision/link_base.obj"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><geometry><mesh filename="collision/link1.obj"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><geometry><mesh filename="collision/link2.obj"/></geometry></collision>
  </link>
  <link name="link3">
    <collision><geometry><mesh filename="collision/link3.obj"/></geometry></collision>
  </link>
  <link name="link4">
    <collision><geometry><mesh filename="collision/link4.obj"/></geometry></collision>
  </link>
  <link name="link5">
    <collision><geometry><mesh filename="collision/link5.obj"/></geometry></collision>
  </link>
  <link name="link6">
    <collision><geometry><mesh filename="collision/link6.obj"/></geometry></collision>
  </link>
  <link name="link7">
    <collision><geometry><mesh filename="collision/link7.obj"/></geometry></collision>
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
  <link name="gripper">
    <collision><geometry><mesh filename="collision/gripper.obj"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><geometry><mesh filename="collision/left_finger.obj"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><geometry><mesh filename="collision/right_finger.obj"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.142137" rpy="0 0 -0"/></joint>
</robot>
