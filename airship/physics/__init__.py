"""The airship's physics: constants, vehicle profiles, frames, the state layout and the
dynamics terms of the model (docs/spec). Pure; imports numpy and numba only."""
