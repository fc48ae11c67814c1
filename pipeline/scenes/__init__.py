"""The built-in scenes, one module each: ``derivatives`` (paper section 5, Fig. 1),
``convection`` (section 6, Figs. 2-3), ``stability`` (stress clouds and spectra) and
``inclusion`` (steady conduction across a circular inclusion, against its exact solution).

Each module registers its scene with :func:`pipeline.scene.register_scene` on import;
:mod:`pipeline.registry` imports them (and any extra scene modules named in
``MMX_EXTRA_SCENES``).
"""
