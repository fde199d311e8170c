"""automata: onboard runtime for learned inverse kinodynamics on a 1/10-scale car."""
