"""Person-specific models learned from the person's own video."""
