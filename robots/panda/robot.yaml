title: Franka Emika Panda with the Franka Hand
tcp: tcp
flange: flange
home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
gripper_opening: 0.079
touch_links: [gripper, left_finger, right_finger]
