"""The edges: ``mavlink`` (the one pymavlink adapter) and ``zenoh_link`` (Zenoh sessions and
publishers). The only modules of the project that import pymavlink or zenoh."""
