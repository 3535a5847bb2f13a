"""The edges: ``mavlink`` (the one pymavlink adapter), ``hil_wire`` (the HIL messages framed
in compiled code, with the dialect's layouts) and ``zenoh_link`` (Zenoh sessions and
publishers). The only modules of the project that import pymavlink or zenoh."""
