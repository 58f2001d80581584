"""Adapters to other APIs: `rlcart.adapters.gym` (Gymnasium envs and their ids) and
`rlcart.adapters.render` (frames and video files). Each loads its own optional dependency
(gymnasium; PIL and imageio), so import the one you use."""
