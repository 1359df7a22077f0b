"""The pythonfmu (FMI 2.0) flavour: slaves that run the numpy reference's step, and their build."""
