"""The vehicle around the control core: modes, arming, failsafe and the scheduler."""
