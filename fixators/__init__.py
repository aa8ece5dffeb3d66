"""fixators package."""
