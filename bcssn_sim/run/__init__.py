"""The closed-loop run: a server and mock-world processes over Zenoh, the episodes handed out to them, the
result.

``closed_loop`` is what ``demo`` and ``eval`` run (``RunConfig`` in, one ``EvalResult`` out, ``--resume``);
``processes`` starts and stops the ``bcssn-sim`` children and waits for a server's ready line; ``dispatch``
hands episode ids to whichever world process is free over its pipes; ``worlds`` is the other end, the world
process's worlds and their one shared Zenoh session. This package sits above ``server``, ``world`` and
``model``: none of them imports it.
"""
