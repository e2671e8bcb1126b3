"""Structured Control Nets (Srouji, Zhang, Salakhutdinov, ICML 2018) on JAX.

An SCN policy is ``a = u_n(s) + K s + b``: a small tanh MLP without output bias (the
nonlinear stream) plus a learned linear controller (the linear stream).
"""

from scn.errors import ScnError

__version__ = "0.1.0"
__all__ = ["ScnError", "__version__"]
