"""Integration: the solvers, the one integration kernel and `simulate`."""
