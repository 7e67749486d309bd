"""The geometry wing: the wall and its generator, the segment grid and the wall queries, the wall
bank that batches them, the safe hovering space (SPEC §3) and the climber's trajectory."""
