"""The world: grid rules, the expert, scenarios, the simulator, bodies, messages, paths."""
