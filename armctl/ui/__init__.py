"""`armctl ui`: drive and teach the arm from a browser.

A peer of the CLI and of teleop on top of `armctl.control`: `session` is the one adapter to the
controller (and to teleop's key handling), `teach` the A2 mode's scene (armctl.kinematics' IK,
iteration by iteration), `server` the aiohttp app that serves the page in `static/` and talks to
it over one websocket per tab.
"""
