"""A pymunk simulator behind the same Driver contract as the real robots.

``drivers.open_driver("sim://centre?seed=0")`` builds a :class:`~sim_backend.driver.SimDriver` for a
named scenario; see :mod:`sim_backend.scenarios`. This package imports only numpy, OpenCV, pymunk
and :mod:`drivers.base`: no learning code.
"""
