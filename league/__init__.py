"""league: the opponent curriculum of SPEC §3, the snapshot tournament and the command line."""
