"""yumi_description: locate and load the YuMi model."""
