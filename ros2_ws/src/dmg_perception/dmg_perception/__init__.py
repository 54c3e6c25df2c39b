"""dmg_perception: see package.xml."""
