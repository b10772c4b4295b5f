<?xml version="1.0"?>
<!-- Franka Emika Panda with the Franka Hand. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision capsules fitted to the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of Panda + PandaGripper; robots/derive_shapes.py). -->
<robot name="panda">
  <link name="link0">
    <collision><origin xyz="-0.0295225 -0.0019155 0.038171" rpy="-3.10563973891553 -1.17107298215992 3.08738149269724"/><geometry><capsule radius="0.107481" length="0.0592628"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><origin xyz="0.005595 -0.053319 0.005681" rpy="-1.16359359499703 -0.229366035669482 0.151239064969232"/><geometry><capsule radius="0.067204" length="0.0403765"/></geometry></collision>
    <collision><origin xyz="0.0033275 0.0020505 -0.150726" rpy="3.04450538343041 -0.0282558605884814 -0.56603908203596"/><geometry><capsule radius="0.063348" length="0.0314667"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><origin xyz="-2.55e-05 0.0031535 0.0446285" rpy="0.0872480095508631 -0.00254543639567356 -0.000111112682736761"/><geometry><capsule radius="0.056387" length="0.0624648"/></geometry></collision>
    <collision><origin xyz="-0.0004725 -0.1584585 -0.003173" rpy="-1.78739986584461 0.0203488739320083 -0.0253131519128899"/><geometry><capsule radius="0.059989" length="0.028259"/></geometry></collision>
  </link>
  <link name="link3">
    <collision><origin xyz="0.0869915 0.040649 0.00578" rpy="1.49428485376304 0.118694340705439 0.109961691184069"/><geometry><capsule radius="0.056058" length="0.0510151"/></geometry></collision>
    <collision><origin xyz="-0.0147345 -0.006915 -0.091931" rpy="0.314135783009848 -0.567771365548532 -0.0923496870312813"/><geometry><capsule radius="0.056199" length="0.0539856"/></geometry></collision>
  </link>
  <link name="link4">
    <collision><origin xyz="0.0222585 -0.022613 0.001477" rpy="1.53599987481316 -0.784240748460523 -0.759962222944646"/><geometry><capsule radius="0.023215" length="0.0951751"/></geometry></collision>
    <collision><origin xyz="0.006118 -0.0074 0.082804" rpy="1.35185659836597 -0.177217315155639 -0.142252024496877"/><geometry><capsule radius="0.047822" length="0.018719"/></geometry></collision>
    <collision><origin xyz="-0.089051 0.10059 -0.0073415" rpy="1.95530037428151 -0.327862452658684 -0.481250415657143"/><geometry><capsule radius="0.05564" length="0.0421464"/></geometry></collision>
    <collision><origin xyz="-0.113893 0.0388955 -0.011132" rpy="3.13859255732384 0.30272574211276 3.12192431631344"/><geometry><capsule radius="0.012653" length="0.0597136"/></geometry></collision>
  </link>
  <link name="link5">
    <collision><origin xyz="-0.0002375 0.0633685 0.002871" rpy="1.49699619703945 -0.0264097830693947 -0.0245294707410249"/><geometry><capsule radius="0.052567" length="0.0553268"/></geometry></collision>
    <collision><origin xyz="-0.002641 0.0243655 -0.2249995" rpy="2.20837675706332 0.00989645663800998 0.0196468190524151"/><geometry><capsule radius="0.060235" length="0.0573952"/></geometry></collision>
  </link>
  <link name="link6">
    <collision><origin xyz="-0.0287645 -0.008768 0.00938" rpy="1.49942291015963 0.208394033986239 0.194120218370891"/><geometry><capsule radius="0.030117" length="0.0574173"/></geometry></collision>
    <collision><origin xyz="-0.000617999999999999 0.003918 0.046428" rpy="-2.32940016868094 -0.81218716320407 1.57078899455583"/><geometry><capsule radius="0.026697" length="0.0525632"/></geometry></collision>
    <collision><origin xyz="0.0773895 0.04349 0.0129625" rpy="-2.52069308669639 0.60231829841254 -1.53843852488363"/><geometry><capsule radius="0.0423" length="0.0410146"/></geometry></collision>
    <collision><origin xyz="0.0883305 -0.0203805 -0.0018205" rpy="1.60711801077514 -0.168669974121472 -0.174879171176459"/><geometry><capsule radius="0.050262" length="0.0291354"/></geometry></collision>
  </link>
  <link name="link7">
    <collision><origin xyz="0.014261 0.0141725 0.0835605" rpy="-1.51537239461822 0.784405358351471 -0.746001903496506"/><geometry><capsule radius="0.053741" length="0.040985"/></geometry></collision>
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
    <collision><origin xyz="0.0043525 0.00484399999999999 0.044176" rpy="-1.53727790359468 0.78172228632826 -0.758384926373394"/><geometry><capsule radius="0.027628" length="0.190215"/></geometry></collision>
    <collision><origin xyz="0.002789 0.002633 -0.001262" rpy="-1.55128152945641 0.784462431096 -0.770770639844914"/><geometry><capsule radius="0.03247" length="0.168271"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><origin xyz="0.0331845 0.0331565 0.1024595" rpy="1.43596890655655 0.796573343193352 0.704447288755623"/><geometry><capsule radius="0.008361" length="0.00984245"/></geometry></collision>
    <collision><origin xyz="0.028276 0.028347 0.0898255" rpy="-1.57421843700265 -0.749381690990967 0.751715710308493"/><geometry><capsule radius="0.005003" length="0.0147684"/></geometry></collision>
    <collision><origin xyz="0.0326965 0.046695 0.0590335" rpy="-0.806901435575918 0.604298431253062 -0.264548709655168"/><geometry><capsule radius="0.011544" length="0.00763308"/></geometry></collision>
    <collision><origin xyz="0.047115 0.032086 0.059855" rpy="-1.2253160502531 0.716208481175662 -0.514439703835168"/><geometry><capsule radius="0.010566" length="0.0106012"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><origin xyz="-0.036667 -0.0366065 0.103577" rpy="1.57294623064564 0.801500611254138 0.803046259908057"/><geometry><capsule radius="0.00337" length="0.0147105"/></geometry></collision>
    <collision><origin xyz="-0.0286155 -0.028627 0.094602" rpy="0.00656777353232553 -0.00176823216497681 -5.80669659198436e-06"/><geometry><capsule radius="0.008899" length="0.0118763"/></geometry></collision>
    <collision><origin xyz="-0.0326965 -0.046695 0.0590335" rpy="0.806901435575918 -0.604298431253062 -0.264548709655168"/><geometry><capsule radius="0.011544" length="0.00763308"/></geometry></collision>
    <collision><origin xyz="-0.047115 -0.032086 0.059855" rpy="1.2253160502531 -0.716208481175662 -0.514439703835168"/><geometry><capsule radius="0.010566" length="0.0106012"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.0929" rpy="0 0 -0.785891016980017"/></joint>
</robot>
