"""The ViZDoom two-route navigation env."""
