"""Closed-loop flight (DESIGN §9, §12 ``e2eplan fly``): a PyBullet quadrotor, a geometric tracking
controller, a depth camera on the body, planners behind one interface, the receding-horizon loop.

- :mod:`e2eplan.sim.config` — the ``sim`` section (vehicle, gains, camera, rates, classical map);
- :mod:`e2eplan.sim.controller` — SE(3) controller with flatness feed-forward, rotor mixer (numpy);
- :mod:`e2eplan.sim.quadrotor` — the rigid body in PyBullet (DIRECT);
- :mod:`e2eplan.sim.planners` — the LoopPlanner protocol, the classical planner, the learned adapter;
- :mod:`e2eplan.sim.tracker` — the control step (yaw command, SE(3) law, mixer; compiled);
- :mod:`e2eplan.sim.brake` — hover, the straight stop, the brake along a verified path;
- :mod:`e2eplan.sim.loop` — ``fly(world, planner, seed, settings) -> Rollout`` (latency in the loop);
- :mod:`e2eplan.sim.rollout` — the :class:`~e2eplan.sim.rollout.Rollout` record;
- :mod:`e2eplan.sim.io` — schema ``e2eplan/rollout``; :mod:`e2eplan.sim.plot` — the flown path;
- :mod:`e2eplan.sim.stage` — ``main`` of ``e2eplan fly``.

Nothing heavy is imported here (``e2eplan.config`` imports :mod:`e2eplan.sim.config`).
"""
