"""Mirror Descent Guided Policy Search (Montgomery & Levine 2016) with dynamics fitted from
samples (Levine & Abbeel 2014): thesis chapter 4. One module per piece, each usable alone:

==================  =============================================================  ============
module              piece                                                          thesis
==================  =============================================================  ============
``dynamics``        per-step linear-Gaussian dynamics fit with a GMM/NIW prior,    4.2, Alg. 3
                    the continuous chart of wrapped states, policy linearisation   line 3
``prior``           the Gaussian-mixture Normal-inverse-Wishart prior              4.2
``linearization``   the network's linear-Gaussian approximation (MDGPS's reference)
``traj_opt``        the C-step: KL-constrained LQ with its dual eta, marginals,    Alg. 3
                    KL, expected cost, the step-size rule                          line 4
``policy``          the S-step: a PyTorch MLP fitted by precision-weighted         Alg. 3
                    regression                                                     line 5
``init``            initial controllers (iLQR, planner + iLQR, model-free)
``algorithm``       :class:`MDGPS`, whose ``iteration`` strings the pieces together
``settings``        :class:`MDGPSSettings`, every option once
==================  =============================================================  ============
"""

from __future__ import annotations

__all__ = ["MDGPS", "MDGPSSettings"]


def __getattr__(name: str):
    # lazy, so that importing the settings (gps-train's configs) loads neither torch nor numba;
    # gpslab.algos.registry finds the algorithm in this package's ``algorithm`` module
    if name == "MDGPS":
        from gpslab.algos.mdgps.algorithm import MDGPS

        return MDGPS
    if name == "MDGPSSettings":
        from gpslab.algos.mdgps.settings import MDGPSSettings

        return MDGPSSettings
    raise AttributeError(f"module 'gpslab.algos.mdgps' has no attribute {name!r}")
