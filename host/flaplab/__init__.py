"""flaplab: learn energy-efficient flapping motions on a 2-DoF wing rig.

Parts (see the README). The package sits above flaplab_sim (the digital rig) and never the
other way round; flaplab.link imports flaplab_sim when it opens a URL, which registers sil://.

  flaplab.protocol   the wire codec (generated from protocol/messages.toml)
  flaplab.link       serial link to a board or the SIL emulator, by pyserial URL or path
  flaplab.session    RigSession: run_episode(trajectory) -> Episode over a link
  flaplab.action     the Fourier action space (report eq. 5.4-5.5)
  flaplab.rewards    rewards and out-of-bounds punishments (report ch. 5.3)
  flaplab.optim      ask/tell optimisers (actor-critic, random search, CMA-ES, BO)
  flaplab.runs       run directories: append-only episodes, checkpoints, resume
  flaplab.rl         chapter 4: the pendulum Gymnasium environment and DDPG
  flaplab.cli        the `flaplab` command
"""

__version__ = "0.1.0"
