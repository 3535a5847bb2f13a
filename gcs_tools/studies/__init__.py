"""Studies: ``compare`` (controllers in process), ``fly`` (one flight over MAVLink), ``demo``
(the main job), ``bench`` and ``plots``."""
