<?xml version="1.0"?>
<!-- Kinova Gen3 (7 DoF) with a Robotiq 2F-85. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision capsules fitted to the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of Kinova3 + Robotiq85Gripper; robots/derive_shapes.py). -->
<robot name="gen3">
  <link name="base_link">
    <collision><origin xyz="-0.002423 -0.0008195 0.079051" rpy="-0.0104988461860304 0.0384581704913533 -0.000201909948555548"/><geometry><capsule radius="0.053008" length="0.130304"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><origin xyz="0.000557 -0.007073 -0.0732715" rpy="3.14060639872052 -0.00439328816756283 -2.69993294767651"/><geometry><capsule radius="0.053229" length="0.111534"/></geometry></collision>
  </link>
  <link name="half_arm_1_link">
    <collision><origin xyz="0.0012955 0.007698 -0.024102" rpy="2.66544991645711 -1.44382104824903 -2.60370154419334"/><geometry><capsule radius="0.042351" length="0.0209154"/></geometry></collision>
    <collision><origin xyz="-3.45e-05 -0.210429 -0.0022455" rpy="2.31496650100424 -0.00709321070220794 -0.0161729975716663"/><geometry><capsule radius="0.047935" length="0.00972769"/></geometry></collision>
  </link>
  <link name="half_arm_2_link">
    <collision><origin xyz="-5.4e-05 -0.0057735 -0.2105725" rpy="-1.54549581334332 0.0759392659581167 -0.0740436203708282"/><geometry><capsule radius="0.049958" length="0.0156591"/></geometry></collision>
    <collision><origin xyz="-0.000116 -3.15e-05 -0.0179615" rpy="-1.36966944097839 1.15488584043939 -0.977976396507568"/><geometry><capsule radius="0.046671" length="0.000260181"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><origin xyz="0.000341 0.0001855 -0.0230685" rpy="3.10934577115454 1.51773637439217 3.107588029048"/><geometry><capsule radius="0.048644" length="0.000584823"/></geometry></collision>
    <collision><origin xyz="-0.0001925 -0.207212 -0.0010685" rpy="-0.849300778446143 -0.00380712571021459 0.00172143921797892"/><geometry><capsule radius="0.035867" length="0.0160226"/></geometry></collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision><origin xyz="0.000703 0.0023385 -0.014704" rpy="1.01003032117592 -0.262755343359806 -0.145842141401569"/><geometry><capsule radius="0.035061" length="0.00542076"/></geometry></collision>
    <collision><origin xyz="0.000184 -0.0158785 -0.102633" rpy="-2.32353408216584 -0.017511387203964 0.0403929832583015"/><geometry><capsule radius="0.042765" length="0.00959425"/></geometry></collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision><origin xyz="0 -0.1022365 0.0044265" rpy="-0.957914608439391 0 -0"/><geometry><capsule radius="0.036144" length="0.0159989"/></geometry></collision>
    <collision><origin xyz="-2.95e-05 -0.004377 -0.023127" rpy="2.12479115201469 -0.0118726374332044 -0.0213047899761447"/><geometry><capsule radius="0.037772" length="0.0103602"/></geometry></collision>
  </link>
  <link name="bracelet_link">
    <collision><origin xyz="0.000741 -0.026279 -0.045338" rpy="1.91911850716738 -0.010615727460148 -0.0151486907055606"/><geometry><capsule radius="0.047989" length="0.0548253"/></geometry></collision>
  </link>
  <joint name="joint_1" type="continuous"><parent link="base_link"/><child link="shoulder_link"/><origin xyz="0 0 0.15643" rpy="3.14159265358979 0 0"/><axis xyz="0 0 1"/><limit effort="39" velocity="1.3963"/></joint>
  <joint name="joint_2" type="revolute"><parent link="shoulder_link"/><child link="half_arm_1_link"/><origin xyz="0 0.005375 -0.12838" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963"/></joint>
  <joint name="joint_3" type="continuous"><parent link="half_arm_1_link"/><child link="half_arm_2_link"/><origin xyz="0 -0.21038 -0.006375" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="39" velocity="1.3963"/></joint>
  <joint name="joint_4" type="revolute"><parent link="half_arm_2_link"/><child link="forearm_link"/><origin xyz="0 0.006375 -0.21038" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963"/></joint>
  <joint name="joint_5" type="continuous"><parent link="forearm_link"/><child link="spherical_wrist_1_link"/><origin xyz="0 -0.20843 -0.006375" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="9" velocity="1.2218"/></joint>
  <joint name="joint_6" type="revolute"><parent link="spherical_wrist_1_link"/><child link="spherical_wrist_2_link"/><origin xyz="0 0.00017505 -0.10593" rpy="1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218"/></joint>
  <joint name="joint_7" type="continuous"><parent link="spherical_wrist_2_link"/><child link="bracelet_link"/><origin xyz="0 -0.10593 -0.00017505" rpy="-1.5707963267949 0 0"/><axis xyz="0 0 1"/><limit effort="9" velocity="1.2218"/></joint>
  <link name="flange"/>
  <joint name="flange_joint" type="fixed"><parent link="bracelet_link"/><child link="flange"/><origin xyz="0 0 -0.061525" rpy="3.14159265358979 0 0"/></joint>
  <link name="gripper">
    <collision><origin xyz="0.0003805 0.00016 0.0369005" rpy="-3.13612497122926 0.0270162591657307 -2.74224001964509"/><geometry><capsule radius="0.042995" length="0.0285418"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><origin xyz="0.0598395 0 0.1175335" rpy="-3.14159265358979 0.473665963604784 -3.14159265358979"/><geometry><capsule radius="0.013538" length="0.0557556"/></geometry></collision>
    <collision><origin xyz="0.0218345 2.5e-06 0.070783" rpy="-0.00149966561647547 0.638934921512525 -0.000496087200208413"/><geometry><capsule radius="0.02127" length="0.0224285"/></geometry></collision>
    <collision><origin xyz="0.064458 2.4999999999999e-06 0.047742" rpy="1.57014687080568 -0.000216485311139797 -0.000216344759095239"/><geometry><capsule radius="0.005079" length="0.018477"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><origin xyz="-0.0598395 -0 0.1175335" rpy="-3.14159265358979 -0.473665963604784 3.14159265358979"/><geometry><capsule radius="0.013538" length="0.0557556"/></geometry></collision>
    <collision><origin xyz="-0.0218345 -2.5e-06 0.070783" rpy="0.00149966561647547 -0.638934921512525 -0.000496087200208413"/><geometry><capsule radius="0.02127" length="0.0224285"/></geometry></collision>
    <collision><origin xyz="-0.064458 -2.4999999999999e-06 0.047742" rpy="-1.57014687080568 0.000216485311139797 -0.000216344759095239"/><geometry><capsule radius="0.005079" length="0.018477"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 -0 0.130324" rpy="0 0 -1.5707923267949"/></joint>
</robot>
