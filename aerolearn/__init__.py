"""aerolearn: learn a flight task from human demonstrations and uncertainty-cued interventions.

Implements Ganesh et al., "Learning Flight Control Systems from Human Demonstrations and
Real-Time Uncertainty-Informed Interventions", as an asyncio daemon plus a pure-Python SITL.
"""

__version__ = "0.1.0"
