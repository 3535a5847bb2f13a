"""Analysis of the model: steady flight (``trim``) and actuator authority (``authority``).
Pure; imports ``airship.physics``, numpy and scipy."""
