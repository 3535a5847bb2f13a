"""The parameter table (one declaration) and the ready parameter sets (``*.parm``)."""
