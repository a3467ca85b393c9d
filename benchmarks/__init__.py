"""Speed, fidelity and physics-choice benchmarks of zoe_env (run from a source checkout)."""
