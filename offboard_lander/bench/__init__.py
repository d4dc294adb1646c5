"""Sweeps at scale: the landing benchmark and the fault matrix as jobs, run on a local process pool or
a Ray cluster, every finished trial cached so that an interrupted run resumes."""
