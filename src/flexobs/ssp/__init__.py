"""The SSP product: the system structure (.ssd), parameter sets (.ssv), ``flexobs build`` and
runs of a variant through the co-simulation master."""
