"""
Simulated time in seconds and the integer nanoseconds of stamps and bags (ROS-free).

Every stamp the node writes (message headers, ``/clock``, bag log times) and every time a
reader takes back from one goes through these functions, so a time is rounded one way
everywhere: to the nearest nanosecond.  The conversions back are the plain products
``ns * 1e-9`` the readers have always used, so the seconds they give are unchanged.

>>> to_ns(0.1), to_stamp(2.5), from_stamp(2, 500_000_000)
(100000000, (2, 500000000), 2.5)
"""

#: Nanoseconds per second (stamps split a time into whole seconds and nanoseconds).
NS_PER_S = 1_000_000_000


def to_ns(t):
    """Return the simulated time ``t`` (s) as integer nanoseconds, rounded to the nearest."""
    return int(round(t * 1e9))


def to_stamp(t):
    """Return ``(sec, nanosec)`` of the simulated time ``t`` (s), as ROS stamps hold it."""
    return divmod(to_ns(t), NS_PER_S)


def from_ns(ns):
    """Return integer nanoseconds (a bag's log time) as seconds."""
    return ns * 1e-9


def from_stamp(sec, nanosec):
    """Return a ROS stamp ``(sec, nanosec)`` as seconds."""
    return sec + nanosec * 1e-9
