"""The landing algorithm as a functional core: pure, synchronous, no I/O, no clock reads.

Every piece takes the time as an argument: ``step(inputs, t)`` -> outputs.
"""
