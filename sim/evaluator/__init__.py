"""nervo.sim.evaluator: gaits evaluated in MuJoCo: the evaluators, evolve, replay, held-out."""
