"""Model quantities the checks and the gain design share, each written once.

- :mod:`.model`: along the reference (B(q), h_dec and h_cen along perfect tracking, the
  switching indices there), Kr B-bar^-1, the Mode-1 coupling matrix Kr B^-1 B-bar Kr^-1, and
  the sample counts of the reaching phase and of the index period;
- :mod:`.band`: the discrete sliding band of each mode, and its noise term;
- :mod:`.laws`: the band of the laws a strategy actually runs.

This layer sits below :mod:`ism_robot.checks` and :mod:`ism_robot.design` (both call it; it
imports neither). :mod:`.model` and :mod:`.band` import no strategy, engine or tool, so that
:class:`~ism_robot.setup.Setup` can hold the band; :mod:`.laws` reads the strategy classes.
"""
