"""The SPH passes, by term, compiled once per model combination as one module.

``sphcli.compile`` builds that module from text: base.py with the combination's bindings
(kernel functions, DIM, GRADIENT, switches: numba freezes them as constants, so a switch
that is off is dead code), then, in the order of ``TERMS``, each term file's text below its
``# --- term ---`` marker (the imports above the marker go in too, less those from base,
which is the same module), then the parallel drivers of the list-walking passes, generated
by sphcli.physics.drivers. The terms read the bindings as globals, which is why they must
live in that one module; each file imports what it uses from base so that it reads (and
lints) on its own. Imported as they are, they are the default combination in 2D; the
default combination's compiled passes, drivers included, are ``sphcli.physics.fused``.

One step's passes (spec sections 2-5):
  density    visits the cell grid (half or full stencil), sums rho_i = m sum_j W_ij
             (mass density; number density n_i = sum_j W_ij gives rho_i = m n_i, the same
             with equal masses), the near-pressure sums D_i, D_near_i when enabled, and
             records each particle's neighbours (r < H) in a list; with CONTINUITY the
             density is state instead, integrated from d rho/dt (divergence);
  eos        p_i and the per-particle factors the gradient forms need;
  forces     walks the neighbour lists: pressure gradient (symmetric, difference or
             canonical form), near-pressure, viscosities, body force;
  radial     the article's radial-velocity averaging (a velocity change, not a force);
  walls      the velocity and pressure boundary particles show the fluid;
  shift      the concentration gradient of particle shifting;
  transport  the transport velocity's background push and correction;
  divergence continuity's d rho/dt;
  surface_tension  the capillary stress's divergence (after forces; its colour gradient
             from the shift pass's body).
Every pair term is a x_ij + b v_ij: on particle i with coefficients (a_i, b) and on j with
(a_j, b) and the opposite sign, a_j = a_i for the forms that conserve momentum.

Neighbour lists: in the half mode particle i lists the j it visits (each pair once, j in
i's slab or the next), so the later passes keep the even/odd slab phases; in the full mode
every particle lists all its neighbours and writes only itself. Each list walk is a body
``_x_i(..., i, ..., scatter)``: with scatter (half lists) it adds each pair's share to j
as well; its drivers ``x_half`` / ``x_full`` are generated.
"""

# The term files, in the order their text goes into the generated module (a term may use
# the functions of the terms before it).
TERMS = ("density", "eos", "forces", "radial", "walls", "shift", "transport", "divergence",
         "surface_tension")
