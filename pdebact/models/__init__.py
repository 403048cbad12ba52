"""The model layer: `builder.build` assembles a model of the scene's kind from the effects it
names; `continuum` and `agents` are the two kinds (each with its per-step order in its
docstring and the outputs the run loop reads); `observables` and `agent_observables` measure
them; `guard` checks their invariants; `window` is the continuum's co-moving window."""
