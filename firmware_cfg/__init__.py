"""firmware_cfg package."""
