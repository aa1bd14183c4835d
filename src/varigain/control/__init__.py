"""The controller: its gains, impedance, law, posture, singularity handling and the drives law."""
