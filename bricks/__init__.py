"""bricks package."""
