"""dmg_executor: see package.xml."""
