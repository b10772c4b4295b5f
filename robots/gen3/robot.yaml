title: Kinova Gen3 (7 DoF) with a Robotiq 2F-85
tcp: tcp
flange: flange
home: [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57]
gripper_opening: 0.085
touch_links: [gripper, left_finger, right_finger]
