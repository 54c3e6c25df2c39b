# Baxter (Rethink Robotics) for the executor: the URDF of example-robot-data 6.0's baxter_description,
# loaded with Pinocchio from the installed wheel (the wheel ships no Python loader). Keys:
# dmg_executor/robot.py; how to bring another robot: docs/EXECUTOR.md, "Another robot".
# Lengths in metres, angles in radians, poses in the URDF's world (its root link `base`, z up).
name: baxter
urdf:
  distribution: example-robot-data     # the pip distribution that installs the robot files
  path: example-robot-data/robots/baxter_description/urdf/baxter.urdf   # under its share/ folder
srdf: example-robot-data/robots/baxter_description/srdf/baxter_manipulation.srdf  # its disabled pairs
arms:                                  # chain order, from the body outwards
  right: [right_s0, right_s1, right_e0, right_e1, right_w0, right_w1, right_w2]
  left: [left_s0, left_s1, left_e0, left_e1, left_w0, left_w1, left_w2]
fingers:                               # the electric grippers: finger 1 driven, finger 2 its mimic
  right: {joints: [r_gripper_l_finger_joint, r_gripper_r_finger_joint], signs: [1, -1]}  # mimic x -1
  left: {joints: [l_gripper_l_finger_joint, l_gripper_r_finger_joint], signs: [1, -1]}
tcp:                                   # the URDF's gripper endpoints, 132.7 mm out of the gripper base:
  right: right_gripper                 # z the approach, y the fingers' travel (finger 1 at +y), at the
  left: left_gripper                   # pads' fingertip end (the tip pads reach 3.5 mm past it)
camera: head_camera_link               # the head camera (optical: z forward, 10 deg down)
holder: left                           # the paddle tips hold (flat 42 mm pads) ...
pusher: right                          # ... the right gripper's closed fingers push with their outer faces
grippers:
  # Numbers from the URDF's collision boxes at zero travel, in the tcp frame (the planner's and
  # world.PadGeometry's keys of robots/yumi/config/gripper.yaml, plus closed_opening).
  left:                                # holding: the paddle tips (l_gripper_*_finger_tip, 42 x 6.5 x 37 mm)
    closed_opening: 0.016              # the paddles' inner faces at y = +-8 mm when closed
    stroke_per_finger: 0.020833        # the URDF's finger joint limit (0 to 20.8 mm each)
    finger_width: 0.042                # the paddle across x (taken over the whole finger: conservative)
    finger_depth: 0.0145               # inner face of the paddle to the outer face of the finger body
    fingertip_to_palm: 0.0335          # the paddle's length back from the tcp (world.PadGeometry)
    finger_length: 0.096               # the finger mounts (l_gripper_*_finger boxes 2) 95.9 mm behind the tcp
    palm_width: 0.058                  # the gripper base (a cylinder of radius 29 mm, its axis along y)
    palm_depth: 0.100                  # its length along y
    max_opening: 0.057                 # 16 + 2 x 20.8 mm
    min_opening: 0.018                 # 2 mm more than closed
  right:                               # pushing: the closed fingers' outer faces, the finger bodies
    closed_opening: 0.0179             # (r_gripper_*_finger boxes 1, 10 x 13.5 x 112.7 mm) 17.9 mm apart
    stroke_per_finger: 0.020833        # inside them its half-round tips (cylinders, r 8 mm) stay clear
    finger_width: 0.010                # of a flat face: they reach y = 19.2 mm, the faces 22.5 mm
    finger_depth: 0.0135
    fingertip_to_palm: 0.1076          # the body's length back from the tcp (it reaches 5.2 mm past it)
table:                                 # our table in front of the robot, its top 30 cm below `base`
  size: [0.8, 1.6, 0.05]
  position: [0.85, 0.0, -0.325]
hold:                                  # scripts/find_hold_pose.py --robot baxter (16 of 16 contacts,
  position: [0.65, 0.1, 0.0]           # the holder's joints 0.58 rad inside their limits): the holding
  rotation:                            # tcp 30 cm above the table, pointing right and forward (z), the
    - [0.7071, 0.0, 0.7071]            # grasp line (y) up, so pushes are horizontal; the pusher above
    - [0.7071, 0.0, -0.7071]
    - [0.0, 1.0, 0.0]
  arms:
    right: [1.2394, -0.9071, -0.6439, 1.1734, 0.3833, 1.4208, 3.0014]
    left: [-0.2248, -0.0571, -0.1416, 1.9361, -1.8359, 1.51, -1.2385]
search:                                # scripts/find_hold_pose.py --robot baxter: the holding tcp's grid,
  x: [0.55, 0.65, 0.75]                # its approach (z) and grasp line (y) directions, the start:
  y: [0.0, 0.1, 0.2]                   # the holder on its own (+y) side, pointing right, like the YuMi's
  z: [0.0]                             # 30 cm above the table, as the YuMi's (a hammer clears it)
  frames:
    z right, y up: [[0, -1, 0], [0, 0, 1]]
    z forward, y up: [[1, 0, 0], [0, 0, 1]]
    z forward, y left: [[1, 0, 0], [0, 1, 0]]
    z right-forward, y up: [[0.7071, -0.7071, 0], [0, 0, 1]]
  start:                               # tcps at (0.6, -+0.4, 0.1), pointing down: IK walks from
    right: [0.947, -1.151, -0.56, 1.834, 0.267, 0.964, 2.628]   # baxter_interface's neutral pose
    left: [-0.947, -1.151, 0.56, 1.834, -0.267, 0.964, -2.628]  # (the right arm mirrors the left)
  pusher_start: [0.75, -0.2, 0.2]      # the pusher's tcp walks here first, pointing down (nearer the body its elbow meets the head)
