"""robotctl: an on-board reinforcement-learning controller for small mobile robots.

Importing the package is cheap and touches no hardware: subpackages are imported where used.
"""

__version__ = "0.1.0"
