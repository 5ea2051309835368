"""agents: the ego learners of docs/model.md §2 (PPO, PBRS, RND, VBRS, BSRS; PPO or A2C actor)."""
