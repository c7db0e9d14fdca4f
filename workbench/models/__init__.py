"""Driving models: DAVE-2 and its MC-Dropout variant, ensembles, mutants, the SelfOracle VAE;
training; checkpoints."""
