"""nervo.host.cognitive: the cognitive module: genome, operators, GP, the evolution engine."""
