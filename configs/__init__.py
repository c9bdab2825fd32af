"""Hydra configuration files of gpslab (``pkg://gpslab.configs``).

Importing this package registers each settings dataclass as a typed Hydra config node
(``algo/ilqr_settings``, ...; :func:`gpslab.settings.register`), so the YAML files of a group
start from those defaults (``defaults: [ilqr_settings, _self_]``) and only choose and override,
and a value of the wrong type is refused while Hydra composes: a default and its type live in
one place, the dataclass.
"""


def _register() -> None:
    from gpslab.algos.distill_settings import register_configs as register_distill
    from gpslab.algos.ilqr_settings import register_configs as register_ilqr
    from gpslab.algos.mdgps.settings import register_configs as register_mdgps
    from gpslab.algos.mpc_settings import register_configs as register_mpc
    from gpslab.algos.planners.settings import register_configs as register_planners
    from gpslab.algos.ppo_settings import register_configs as register_ppo
    from gpslab.algos.sac_settings import register_configs as register_sac

    register_distill()
    register_ilqr()
    register_mdgps()
    register_mpc()
    register_planners()
    register_ppo()
    register_sac()


_register()
