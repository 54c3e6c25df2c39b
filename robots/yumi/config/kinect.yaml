# Kinect v2 depth camera (approximate intrinsics; see ../shared/FACTS.md).
width: 512
height: 424
fx: 365.0
fy: 365.0
cx: 256.0
cy: 212.0
min_range: 0.5     # m
max_range: 4.5     # m
rate: 30.0         # Hz
# Depth noise model: sigma(z) = noise_a + noise_b * z^2 (m); about 1 to 3 mm at 1 m.
noise_a: 0.0008
noise_b: 0.0012
