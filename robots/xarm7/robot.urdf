<?xml version="1.0"?>
<!-- UFACTORY xArm7 with the xArm gripper. Written by robots/generate.py from ../shared/reference/robot-kinematics.md;
     collision capsules fitted to the vendor meshes (shapes.json: robosuite 1.5.2 (MuJoCo 3.3.7) collision meshes of XArm7 + XArm7Gripper; robots/derive_shapes.py). -->
<robot name="xarm7">
  <link name="link_base">
    <collision><origin xyz="-0.07176 0.0027715 0.010751" rpy="0.114318588594807 -0.895180033879077 -0.0549288087233561"/><geometry><capsule radius="0.022646" length="0.0271529"/></geometry></collision>
    <collision><origin xyz="0.005297 -0.030266 -0.0001545" rpy="0.287880453614666 1.50368208041694 0.269413156519316"/><geometry><capsule radius="0.034159" length="0.0786731"/></geometry></collision>
    <collision><origin xyz="0.0096425 0.0389415 0.000746" rpy="1.38409857048421 1.32843153266749 1.15112248665031"/><geometry><capsule radius="0.024216" length="0.102587"/></geometry></collision>
    <collision><origin xyz="-5e-06 5.5e-06 0.1547105" rpy="1.48013643959406 0.497618673362356 0.455979894863672"/><geometry><capsule radius="0.047503" length="1.25698e-05"/></geometry></collision>
  </link>
  <link name="link1">
    <collision><origin xyz="0.0019225 0.006923 -0.0271535" rpy="-0.41055727234288 0.139410598840238 -0.0290719481413896"/><geometry><capsule radius="0.077749" length="0.0619965"/></geometry></collision>
  </link>
  <link name="link2">
    <collision><origin xyz="0.001447 -0.1113735 0.027227" rpy="-0.00466111800968587 -0.00957644062655203 2.23186709106993e-05"/><geometry><capsule radius="0.049451" length="0.0628636"/></geometry></collision>
    <collision><origin xyz="-0.001778 -0.176519 -0.005525" rpy="0.917851637251604 0.277317524359325 0.137692821989607"/><geometry><capsule radius="0.044792" length="0.0138726"/></geometry></collision>
    <collision><origin xyz="-0.0009265 -0.056156 0.0833405" rpy="-1.56624889107082 -0.00487944445346254 0.00485730587961239"/><geometry><capsule radius="0.050363" length="0.108414"/></geometry></collision>
  </link>
  <link name="link3">
    <collision><origin xyz="0.043848 0.002122 0.0002725" rpy="-1.56368583420474 -0.220124654001624 0.218577430726452"/><geometry><capsule radius="0.052359" length="0.0785432"/></geometry></collision>
    <collision><origin xyz="-0.0182295 0.039937 -0.021544" rpy="2.26575964236969 -0.803697451449554 -1.47399992986047"/><geometry><capsule radius="0.022341" length="0.0245928"/></geometry></collision>
    <collision><origin xyz="-0.008723 -0.0190725 -0.061467" rpy="-2.23029654856315 0.281709624659252 -0.563317979071507"/><geometry><capsule radius="0.050363" length="0.0522521"/></geometry></collision>
  </link>
  <link name="link4">
    <collision><origin xyz="0.015347 -0.0210615 0.081156" rpy="-1.88018898515453 -0.728662987014194 0.962608274310856"/><geometry><capsule radius="0.047022" length="0.0497002"/></geometry></collision>
    <collision><origin xyz="0.08082 -0.1180365 -0.00156" rpy="1.52664034639236 -0.0864594702362445 -0.0827279960022441"/><geometry><capsule radius="0.045039" length="0.071174"/></geometry></collision>
    <collision><origin xyz="0.082625 -0.081777 0.085713" rpy="0.98951429413211 -0.521715145582868 -0.286068931869629"/><geometry><capsule radius="0.037039" length="0.0639768"/></geometry></collision>
  </link>
  <link name="link5">
    <collision><origin xyz="0.006682 0.0028675 -0.1540575" rpy="2.21376662446205 0.330388603045687 0.643271901428382"/><geometry><capsule radius="0.052771" length="0.030671"/></geometry></collision>
    <collision><origin xyz="0.001067 0.0470885 -0.0246565" rpy="0.37424115160507 -0.00238424699589588 -0.00045142293842318"/><geometry><capsule radius="0.050499" length="0.0528469"/></geometry></collision>
  </link>
  <link name="link6">
    <collision><origin xyz="0.0907455 -0.019926 -0.004416" rpy="0.0282040826041797 0.275403389018481 0.00390873930107472"/><geometry><capsule radius="0.023298" length="0.0447349"/></geometry></collision>
    <collision><origin xyz="0.076013 0.050838 -0.004564" rpy="3.02879565254509 0.00283027006869845 0.0501197478077207"/><geometry><capsule radius="0.041242" length="0.00918641"/></geometry></collision>
    <collision><origin xyz="-0.009566 -0.0026155 0.016501" rpy="0.117824183387632 -0.208078759210919 -0.0123168730993556"/><geometry><capsule radius="0.039034" length="0.0156065"/></geometry></collision>
    <collision><origin xyz="-0.0265295 -0.011943 0.045552" rpy="-1.57405551770877 -0.415702516642726 0.417020650619299"/><geometry><capsule radius="0.018095" length="0.0114032"/></geometry></collision>
  </link>
  <link name="link7">
    <collision><origin xyz="0.000312 -0.0062165 -0.014005" rpy="1.57160258317103 0.0838150860954176 0.0838826105794777"/><geometry><capsule radius="0.039888" length="0.0124467"/></geometry></collision>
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
    <collision><origin xyz="0.003963 -8.75e-05 0.0575175" rpy="3.13772501314045 0.0109173354893095 2.46065777819393"/><geometry><capsule radius="0.054409" length="0.04525"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper"/><origin xyz="0 0 0"/></joint>
  <link name="left_finger">
    <collision><origin xyz="-0.000734 -0.024143 0.0673165" rpy="-0.24494434839213 -0.207496991134649 0.0256310627874934"/><geometry><capsule radius="0.018278" length="0.00722291"/></geometry></collision>
    <collision><origin xyz="-0.0002755 -0.061448 0.0927995" rpy="1.80191122439585 0.0284095675532177 0.0358694615695171"/><geometry><capsule radius="0.01511" length="0.0307332"/></geometry></collision>
    <collision><origin xyz="3.54999999999999e-05 -0.049476 0.15796" rpy="0.61651537339084 1.48631747643811 0.569278973936468"/><geometry><capsule radius="0.011069" length="0.0110685"/></geometry></collision>
    <collision><origin xyz="7.00000000000006e-06 -0.05257 0.118307" rpy="0.510488321916769 -1.54601141241784 -0.498507404382844"/><geometry><capsule radius="0.011585" length="0.0138743"/></geometry></collision>
  </link>
  <joint name="left_finger_joint" type="fixed"><parent link="flange"/><child link="left_finger"/><origin xyz="0 0 0"/></joint>
  <link name="right_finger">
    <collision><origin xyz="0.000312 0.02373 0.065595" rpy="0.204467757964079 0.00162436684080544 0.000166646346974874"/><geometry><capsule radius="0.016677" length="0.0123125"/></geometry></collision>
    <collision><origin xyz="4.44999999999994e-05 0.043498 0.0961785" rpy="-0.721654850864859 1.56961604552085 -0.720875469367103"/><geometry><capsule radius="0.000203" length="0.028215"/></geometry></collision>
    <collision><origin xyz="-3.54999999999999e-05 0.049476 0.15796" rpy="-0.61651537339084 -1.48631747643811 0.569278973936468"/><geometry><capsule radius="0.011069" length="0.0110685"/></geometry></collision>
    <collision><origin xyz="0.000411 0.0619285 0.1052815" rpy="-2.42935202824028 -0.000705240468499178 0.00189590950708819"/><geometry><capsule radius="0.016714" length="0.0397028"/></geometry></collision>
  </link>
  <joint name="right_finger_joint" type="fixed"><parent link="flange"/><child link="right_finger"/><origin xyz="0 0 0"/></joint>
  <link name="tcp"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0.142137" rpy="0 0 -0"/></joint>
</robot>
