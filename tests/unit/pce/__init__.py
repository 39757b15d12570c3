"""Tests of the polynomial-chaos layer (:mod:`swarm.pce`)."""
