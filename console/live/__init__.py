"""The live side: the engine process, its link and supervision, trials, gains and knobs, events."""
