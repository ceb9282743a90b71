"""A link impairment proxy: what a field radio does to MAVLink, reproducibly, on loopback.

``impairment`` says what a direction of the link suffers (validated at the boundary), ``model``
decides the fate of every datagram from a seeded random stream (pure: no sockets, no clock of its
own), ``proxy`` moves datagrams through asyncio UDP sockets according to those decisions, and
``cli`` is ``sim_vehicles proxy``.  Nothing here knows MAVLink: the proxy carries bytes, like
Linux ``netem`` on a router, so it impairs any UDP protocol the same way.
"""
