"""The fault list of issue 10, one module per room.

Each module in this package defines ``CHECKS``: a list of ``(item, name, check)`` where ``item`` is
the issue-10 item number as a string (``"6"``), ``name`` a short description, and ``check()`` a
callable that reproduces the fault as a user would (real processes, sockets, files) and returns
``(ok, detail)``: ``ok`` is True when the fault no longer happens. ``benchmarks/fault_list.py``
runs them all.
"""
