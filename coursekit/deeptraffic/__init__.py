"""DeepTraffic: a faithful, vectorised port of the MIT 6.S094 DeepTraffic game.

Students train a network to drive the red ego car through dense highway traffic as fast as
possible; a policy is scored by its average speed in mph over 500 runs of 2000 frames, exactly
as the course website scored it.

Modules (read in this order)
----------------------------
``config``   the road's constants and the student's parameters (``DeepTrafficConfig``)
``rng``      the Park-Miller generator of the original
``exact``    the game on one road in plain Python floats (``ExactRoad``): the rules as the
             original runs them, and the engine of exact mode
``sim``      the same game, frame by frame, on many roads at once (``Simulation``)
``kernels``  ``sim``'s speed layer: the roads' occupancy map, stamping, the safety system
``compiled`` the same steps as one loop per road compiled by numba (``sim``'s other engine)
``policy``   constant policies, callables and ConvNetJS networks (``from_convnetjs``)
``evaluate`` the original evaluation, ``mode="exact"`` (run for run) or ``"fast"``
``decisions`` the decision-level step API for learners (``DecisionSim``)
``env``      Gymnasium environments (``DeepTrafficEnv``, ``DeepTrafficVectorEnv``)
``brain``    the learner, ConvNetJS's ``deepqlearn.Brain`` in torch (``TrainingConfig``)
``train``    training on many roads at once (``train``)
``agent``    a trained net as a policy, and its file (``Agent``, ``load_agent``)
``leaderboard`` the course competition

Quick start::

    from coursekit.deeptraffic import evaluate
    evaluate(0).score                 # "no action": 51.57 mph, as the original
    evaluate(0, mode="fast").score    # the same game on 500 independent roads at once
"""

from coursekit.deeptraffic.agent import Agent, NetFileError, load_agent
from coursekit.deeptraffic.brain import Brain, TrainingConfig, default_config
from coursekit.deeptraffic.config import ACTIONS, DeepTrafficConfig
from coursekit.deeptraffic.evaluate import EvaluationResult, evaluate, evaluate_many, score_of_runs
from coursekit.deeptraffic.policy import ConstantPolicy, ConvNetJSNet, as_policy, from_convnetjs
from coursekit.deeptraffic.sim import Simulation
from coursekit.deeptraffic.train import train

__all__ = [
           "ACTIONS",
           "Agent",
           "Brain",
           "ConstantPolicy",
           "ConvNetJSNet",
           "DeepTrafficConfig",
           "EvaluationResult",
           "NetFileError",
           "Simulation",
           "TrainingConfig",
           "as_policy",
           "default_config",
           "evaluate",
           "evaluate_many",
           "from_convnetjs",
           "load_agent",
           "score_of_runs",
           "train",
]
