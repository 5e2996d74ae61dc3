"""Studies built on the library: cable-mass sweeps of the truth simulator."""
