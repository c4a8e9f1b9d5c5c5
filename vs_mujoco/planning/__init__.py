"""Polynomial path planning with depth, obstacle, field-of-view and occlusion constraints
(the paper's Sections 4.1-4.2).

Every constraint is a polynomial in the path abscissa w that must stay positive on [0, 1]
(eq. 44). They are built with + - * from the path's q(w) and t(w)
(:mod:`vs_mujoco.geometry.path`):
as exact ``numpy.polynomial.Chebyshev`` polynomials on [0, 1] (the products are convolutions
in the Chebyshev basis, well conditioned where the paper's monomial coefficients reach 1e35),
or, by the very same code, as values at sample points.

One module per constraint kind, each a :class:`~.constraint.Constraint` that gives both its
polynomial(s) and its sampled geometric margin:

* :mod:`.depth`: ``g1 = Q (z_o - r - margin)``;
* :mod:`.fov`: g5..g8 with the sign conditions h5..h8 and g_d;
* :mod:`.obstacle`: ``g2 = |l - t(w)|^2 - S^2``;
* :mod:`.reach`: the arm's wrist point within its reach of the shoulder (not the paper's);
* :mod:`.occlusion`: the exact sphere cone test ``P1 P2 - s^2`` and the paper's eq. (47)
  (sampled only);
* :mod:`.separation`: circle pairs by eq. (47) (sampled only).

The rest: :mod:`.terms` (the shared q(w), t(w), conics and ellipse terms), :mod:`.problem`
(:class:`~.problem.Problem` and its constraints), :mod:`.certify` (margins, g*, exact
minima), :mod:`.optimize` (Nelder-Mead on g*), :mod:`.plan` (:class:`~.plan.Plan`,
segmentation, plan.json), :mod:`.trajectory` (the time law and the timed reference),
:mod:`.time_law` (the time-optimal parametrisation by toppra), :mod:`.allowance` (what
execution adds to the image margins: the ``thin_margin`` note), :mod:`.execution_check` (the
kinematic dry run), :mod:`.arm` (the arm's reach, IK and
execution checks), :mod:`.scene_planner` (a scene's planning task).

Corrections to the paper (see the documentation; checked in tests/planning/test_optimize.py
and tests/planning/test_constraints.py):

* |q(w)| != 1. With ``Q = |q(w)|^2`` (degree 2 sigma) the camera-frame centre and normal built
  from eq. (25) are ``Q x`` and ``Q n``; the radius terms are scaled to match (``r Q``,
  ``r^2 Q^2``), so each polynomial is a positive multiple of the true-geometry condition:
  depth ``g1 = Q (z_o - r - margin)``, circle conic ``k = Q^4 delta^2 K(eq. 7)``, sphere conic
  ``k = -Q^2 K(eq. 9)`` (sign flipped to the positive-definite convention), and the obstacle
  ``g2 = |l - t(w)|^2 - S^2`` needs no rotation at all.
* Field of view: the true image box (principal point where it is, not at the centre, eq. 36)
  shrunk by ``fov_margin_px``, and with each ``g5..g8 = g_d^3 ((zeta - Xbar)^2 - mu20)`` the
  sign condition ``h5..h8`` (the centroid on the right side of the border) and ``g_d > 0`` (a
  real ellipse), without which g5 > 0 also holds for an ellipse entirely outside the image.
* Sphere occlusion, exact (``occlusion = "exact"``): the images of two spheres are disjoint
  iff the angle between the centre rays exceeds the sum of the half-angles of their cones
  (:mod:`.occlusion`). The pixel margin ``occlusion_margin_px`` is checked on the samples. The
  paper's eq. (47) (necessary, not sufficient) is offered as ``occlusion = "paper"``, on samples
  only.

The objective. Each constraint also has a geometric margin in its own unit (px in the image,
m in space), computed on a dense grid of w. ``g*`` is the smallest margin over constraints and
w, each divided by its unit scale (100 px; 0.1 m): dimensionless, > 0 iff every margin holds.
The free coefficients (b, d) are chosen by Nelder-Mead to raise g* (:mod:`.optimize`). A plan
is feasible when g* > ``g_star_margin`` on the grid *and* every polynomial's exact minimum on
[0, 1] is positive (:func:`~.certify.poly_min`).
"""
