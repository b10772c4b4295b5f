title: Universal Robots UR5e with a Robotiq 2F-85
tcp: tcp
flange: flange
home: [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]
gripper_opening: 0.085
touch_links: [gripper, left_finger, right_finger]
