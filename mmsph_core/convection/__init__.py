"""The kinematic thermal-convection problem of the paper's section 6, apart from any
experiment around it.

* :mod:`.model`: the semi-discrete models (``ParticleModel``: lsq, mado = IDO-SPH and
  classic SPH on fixed or moving particles; ``GridModel``: fd and ido on the lattice), the
  particle advection, and the time loop :func:`~.model.simulate`. A model regularises its
  particles through a hook the loop calls (``needs_remesh(t)`` / ``remesh(t, y,
  history)``); the loop, not the model, hands a multistep method its history.
* :mod:`.reference`: the cellular velocity field and the Galerkin reference solution.
"""
