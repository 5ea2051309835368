"""agents: the ego learners of SPEC §2 (PPO, PBRS, RND, VBRS, BSRS; PPO or A2C actor)."""
