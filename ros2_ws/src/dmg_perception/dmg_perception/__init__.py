"""dmg_perception: Kinect depth to a completed object cloud — self-filter, segmentation, the learned shape prior."""
