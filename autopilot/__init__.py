"""Autopilot core: guidance, observers, control, allocation."""
