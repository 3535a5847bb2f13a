"""Missions: the item type and its checks (``items``), QGC WPL 110 files (``wpl``), reference
trajectories (``trajectory``), home and geodetic positions (``geodesy``). Pure: no sockets, no
clock."""
