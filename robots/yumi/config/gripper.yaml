# ABB SmartGripper as the planner models it (metres). Sources: ../shared/FACTS.md.
# Each finger pad touches the object at its fingertip contact point; the finger extends from the
# contact towards the palm (along -z of the gripper frame) for finger_length.
finger_length: 0.040   # usable finger length from the fingertip towards the palm (the 2018 DMG's value)
finger_width: 0.022    # finger extent across the grasp plane, along x of the gripper frame
finger_depth: 0.008    # pad thickness along the grasp line (y of the gripper frame)
stroke_per_finger: 0.025  # each prismatic finger travels 0 to 25 mm (URDF limit)
max_opening: 0.070     # widest grasp the planner accepts (the 2018 DMG's limit; the hardware stroke is 0.050)
min_opening: 0.002     # narrowest grasp: the fingers must not touch each other
palm_width: 0.069      # gripper base across x
palm_depth: 0.083      # gripper base along y
palm_height: 0.0837    # gripper base along z (approach), the URDF's box (FACTS.md's 93 mm is a bounding box, approx)
fingertip_to_palm: 0.054  # pad length back from the fingertip contact, along -z (the URDF's pad box; the contact is 52.3 mm from the palm face)
