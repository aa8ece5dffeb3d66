"""liquifab package."""
