"""The studies of the seeds (``robotctl experiment``): the corridor with a supervisor
(``corridor``), seed 000's Khepera comparisons (``khepera``) and its arm's bound avoidance
(``arm_bounds``). The only room of robotctl that imports ``sim_backend``."""
