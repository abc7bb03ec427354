"""Running work in worker processes a crash cannot spread from: :mod:`.pool` (the parent's
side: time and memory limits, a lost worker is a failed task) and :mod:`.worker` (the child).

The lowest floor (standard library only): the pymeshlab layer uses it for curvature methods
that can abort the process, and ``runs`` and ``evaluation`` for their pools.
"""
