"""Du et al. (2022)'s continuous goal domains (yuqingd/cusp) as pure-JAX worlds of the interface
in ``zone.envs.base``. ``point_mass``: dm_control's point mass with cusp's goals."""

from zone.envs.domains.point_mass import (PointMassDomain, PointMassState, in_domain_goals,
                                          sample_test_goals)

__all__ = ["PointMassDomain", "PointMassState", "in_domain_goals", "sample_test_goals"]
