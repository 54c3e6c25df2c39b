"""dmg_executor: the robot side — the simulated YuMi, recorded bags and their player (dual-arm pushes to come)."""
