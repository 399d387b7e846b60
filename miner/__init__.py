"""miner: the search (MCTS guided by InferAgent, OrchestraAgent, JudgeAgent), the action
space, the environment protocol and its environments (virtual phone, ADB device), and the
agent backends.  The search produces events; ``miner.session`` commits them to m2store."""
