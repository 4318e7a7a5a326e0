"""Closed-loop flight (DESIGN §9, §12 ``e2eplan fly``): a PyBullet quadrotor, a geometric tracking
controller, a depth camera on the body, planners behind one interface, the receding-horizon loop.

- :mod:`e2eplan.sim.config` — the ``sim`` section (vehicle, gains, camera, rates, classical map);
- :mod:`e2eplan.sim.controller` — SE(3) controller with flatness feed-forward, rotor mixer (numpy);
- :mod:`e2eplan.sim.quadrotor` — the rigid body in PyBullet (DIRECT);
- :mod:`e2eplan.sim.planners` — the Planner protocol and the classical planner;
- :mod:`e2eplan.sim.loop` — ``fly(world, planner, seed, settings) -> Rollout``;
- :mod:`e2eplan.sim.io` — schema ``e2eplan/rollout``; :mod:`e2eplan.sim.plot` — the flown path;
- :mod:`e2eplan.sim.stage` — ``main`` of ``e2eplan fly``.

Nothing heavy is imported here (``e2eplan.config`` imports :mod:`e2eplan.sim.config`).
"""
