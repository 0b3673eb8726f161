"""The model analysed offline: the symbolic derivation (sympy), the linearisation and the
scipy reference integration."""
