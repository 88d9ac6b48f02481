"""Select CasADi's NumPy interoperability mode (as ``pikempc.base`` does) to avoid its warning."""

import casadi as ca

if hasattr(ca.GlobalOptions, "setNumpyMode"):
    ca.GlobalOptions.setNumpyMode(1)
