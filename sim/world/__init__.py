"""nervo.sim.world: bodies in MuJoCo: bodies, servo bodies, terrains, terminals, falls."""
