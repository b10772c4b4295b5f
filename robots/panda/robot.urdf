<?xml version="1.0"?>
<!-- Franka Emika Panda with the Franka Hand. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision polytopes bounding the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of Panda + PandaGripper; robots/derive_shapes.py). -->
<robot name="panda">
  <link name="link0">
    <collision><geometry><mesh filename="collision/link0.obj"/></geometry></collision>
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
  <joint name="joint1" type="revolute"><parent link="link0"/><child link="link1"/><origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/><origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/><origin xyz="0 -0.316 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/><origin xyz="0.0825 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/><origin xyz="-0.0825 0.384 0" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/><origin xyz="0 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/></joint>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/><origin xyz="0.088 0 0" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="link7"/><child link="flange"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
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
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.0929" rpy="0 0 -0.785891016980017"/></joint>
</robot>
