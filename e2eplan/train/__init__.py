"""Stage ``train``: imitation (w/o Opt.) and joint (w/ Opt.) training of the planner network (DESIGN §7).

:mod:`config` (``TrainConfig``, the ``Mode`` and ``Unseen`` enums), :mod:`data` (samples in
memory, local obstacles, the primitives the camera can see), :mod:`loop` (fit / evaluate, DDP),
:mod:`checkpoint` (network ↔ arrays), :mod:`io` (schema ``e2eplan/model``), :mod:`stage`
(``main``), :mod:`plot` (training curves).
"""
