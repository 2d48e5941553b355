"""Reinforcement learning for crowd navigation: the DS-RNN actor-critic network, its RNN+Attn
ablation (``networks``) and their PPO training.

Recurrent state is data: networks take ``(obs, hidden, done)`` and return the new hidden state;
nothing recurrent is stored inside a module.
"""
