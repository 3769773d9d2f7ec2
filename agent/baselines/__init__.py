"""Two classic exploration methods on the onboard interface (`agent.interface`), to compare
the paper's onboard against (``bench.compare``): the nearest frontier on the own SLAM map
(Yamauchi 1997, `agent.baselines.frontier`) and a random walk that bounces off what its
beams see (`agent.baselines.random_walk`)."""
