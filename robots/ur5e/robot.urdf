<?xml version="1.0"?>
<!-- Universal Robots UR5e with a Robotiq 2F-85. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision capsules fitted to the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of UR5e + Robotiq85Gripper; robots/derive_shapes.py). -->
<robot name="ur5e">
  <link name="base">
    <collision><origin xyz="-0.0004155 -0.0003275 0.03567" rpy="-3.10294201750047 0.0240092495141436 -1.11163595728908"/><geometry><capsule radius="0.080421" length="0.01737"/></geometry></collision>
  </link>
  <link name="shoulder_link">
    <collision><origin xyz="0.011844 0.013161 -0.004226" rpy="-0.607250108647361 -0.156265342108276 0.0490499458441818"/><geometry><capsule radius="0.089253" length="0.021474"/></geometry></collision>
  </link>
  <link name="upper_arm_link">
    <collision><origin xyz="-0.000906 -0.0772455 0.4243935" rpy="0.00840316354765548 1.39026182684469 0.0070082413162422"/><geometry><capsule radius="0.0579" length="0.00198831"/></geometry></collision>
    <collision><origin xyz="-0.000325 0.039324 0.426713" rpy="-2.68438153321944 0.0208410414614246 -0.0895156760384359"/><geometry><capsule radius="0.060413" length="0.0080616"/></geometry></collision>
    <collision><origin xyz="-0.000185 -0.0040645 -0.000692" rpy="1.67752606585279 0.00431864438670629 0.00480604322711256"/><geometry><capsule radius="0.061804" length="0.0778024"/></geometry></collision>
  </link>
  <link name="forearm_link">
    <collision><origin xyz="0.0005065 0.0494815 0.392227" rpy="1.31019393504732 1.41525312853086 1.16283050404444"/><geometry><capsule radius="0.038061" length="0.00010021"/></geometry></collision>
    <collision><origin xyz="0.0009055 -0.032001 0.3959395" rpy="-0.858488416907026 -0.114802698819275 0.052591613182618"/><geometry><capsule radius="0.040707" length="0.00418155"/></geometry></collision>
    <collision><origin xyz="0.0034465 -0.0136125 0.0284215" rpy="0.269370256158063 -1.24194852762674 -0.193272168587904"/><geometry><capsule radius="0.04861" length="0.017767"/></geometry></collision>
    <collision><origin xyz="0.000521000000000001 0.0306835 -0.0129765" rpy="1.68767230030406 1.4445771620048 1.56138379454864"/><geometry><capsule radius="0.050659" length="0.0299059"/></geometry></collision>
  </link>
  <link name="wrist_1_link">
    <collision><origin xyz="0.000448 0.128963 -0.031149" rpy="2.23590356687404 0.00206599640409686 0.0042460523408304"/><geometry><capsule radius="0.040187" length="0.0067764"/></geometry></collision>
    <collision><origin xyz="0.0001865 0.05394 -0.0004295" rpy="-0.113622616106124 -0.83877993334617 0.0507013330999921"/><geometry><capsule radius="0.037504" length="0.00050146"/></geometry></collision>
    <collision><origin xyz="0.000162 0.1609215 0.031457" rpy="-2.98438803523225 0.0244975286237089 -0.308565847952997"/><geometry><capsule radius="0.020549" length="0.0380485"/></geometry></collision>
    <collision><origin xyz="1.10000000000001e-05 0.1261175 0.052984" rpy="-0.264488382549489 1.54985193114083 -0.259067800119977"/><geometry><capsule radius="0.036916" length="0.00237452"/></geometry></collision>
  </link>
  <link name="wrist_2_link">
    <collision><origin xyz="0.0008345 0.00122 0.0966655" rpy="-1.43887726832002 -0.00779267662390048 0.00682697871004914"/><geometry><capsule radius="0.057443" length="0.0191207"/></geometry></collision>
  </link>
  <link name="wrist_3_link">
    <collision><origin xyz="0.0003545 0.071456 0.0008305" rpy="-0.0429114946690645 -0.128361610596237 0.00275830358363502"/><geometry><capsule radius="0.042536" length="0.00267949"/></geometry></collision>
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
    <collision><origin xyz="0.00016 -0.0003805 0.0369005" rpy="3.11457599078254 0.0054656870907776 0.399204934118729"/><geometry><capsule radius="0.042995" length="0.0285418"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><origin xyz="0 -0.059796 0.1174675" rpy="2.66138485481234 0 0"/><geometry><capsule radius="0.013533" length="0.0558226"/></geometry></collision>
    <collision><origin xyz="0.0002105 -0.0647795 0.0472935" rpy="-0.5939951859791 -1.50569294168271 0.558506978881829"/><geometry><capsule radius="0.004468" length="0.0220537"/></geometry></collision>
    <collision><origin xyz="-1.45e-05 -0.0217865 0.070925" rpy="0.630613523938509 -0.0023045142707499 -0.000751707067243867"/><geometry><capsule radius="0.021332" length="0.0221305"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><origin xyz="0 0.059796 0.1174675" rpy="-2.66138485481234 -0 0"/><geometry><capsule radius="0.013533" length="0.0558226"/></geometry></collision>
    <collision><origin xyz="-0.0002105 0.0647795 0.0472935" rpy="0.5939951859791 1.50569294168271 0.558506978881829"/><geometry><capsule radius="0.004468" length="0.0220537"/></geometry></collision>
    <collision><origin xyz="1.45e-05 0.0217865 0.070925" rpy="-0.630613523938509 0.0023045142707499 -0.000751707067243867"/><geometry><capsule radius="0.021332" length="0.0221305"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.130324" rpy="0 0 0"/></joint>
</robot>
