title: UFACTORY xArm7 with the xArm gripper (primary robot of the paper)
tcp: tcp
flange: flange
home: [0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0]
gripper_opening: 0.089
touch_links: [gripper, left_finger, right_finger]
