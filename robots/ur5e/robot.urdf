<?xml version="1.0"?>
<!-- Universal Robots UR5e with a Robotiq 2F-85. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision polytopes bounding the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of UR5e + Robotiq85Gripper; robots/derive_shapes.py). -->
<robot name="ur5e">
  <link name="base">
    <collision><geometry><mesh filename="collision/base.obj"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><geometry><mesh filename="collision/shoulder_link.obj"/></geometry></collision>
  </link>
  <link name="upper_arm_link">
    <collision><geometry><mesh filename="collision/upper_arm_link.obj"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><geometry><mesh filename="collision/forearm_link.obj"/></geometry></collision>
  </link>
  <link name="wrist_1_link">
    <collision><geometry><mesh filename="collision/wrist_1_link.obj"/></geometry></collision>
  </link>
  <link name="wrist_2_link">
    <collision><geometry><mesh filename="collision/wrist_2_link.obj"/></geometry></collision>
  </link>
  <link name="wrist_3_link">
    <collision><geometry><mesh filename="collision/wrist_3_link.obj"/></geometry></collision>
  </link>
  <joint name="shoulder_pan_joint" type="revolute"><parent link="base"/><child link="shoulder_link"/><origin xyz="0 0 0.163" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="150" velocity="3.14159"/></joint>
  <joint name="shoulder_lift_joint" type="revolute"><parent link="shoulder_link"/><child link="upper_arm_link"/><origin xyz="0 0.138 0" rpy="0 1.5707963267949 0"/><axis xyz="0 1 0"/><limit lower="-6.28319" upper="6.28319" effort="150" velocity="3.14159"/></joint>
  <joint name="elbow_joint" type="revolute"><parent link="upper_arm_link"/><child link="forearm_link"/><origin xyz="0 -0.131 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.1415" upper="3.1415" effort="150" velocity="3.14159"/></joint>
  <joint name="wrist_1_joint" type="revolute"><parent link="forearm_link"/><child link="wrist_1_link"/><origin xyz="0 0 0.392" rpy="0 1.5707963267949 0"/><axis xyz="0 1 0"/><limit lower="-6.28319" upper="6.28319" effort="28" velocity="3.14159"/></joint>
  <joint name="wrist_2_joint" type="revolute"><parent link="wrist_1_link"/><child link="wrist_2_link"/><origin xyz="0 0.127 0" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-6.28319" upper="6.28319" effort="28" velocity="3.14159"/></joint>
  <joint name="wrist_3_joint" type="revolute"><parent link="wrist_2_link"/><child link="wrist_3_link"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-6.28319" upper="6.28319" effort="28" velocity="3.14159"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="wrist_3_link"/><child link="flange"/><origin xyz="0 0.1 0" rpy="-1.5707963267949 0 0"/></joint>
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
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.130324" rpy="0 0 0"/></joint>
</robot>
