"""Scripted demonstrations, one script and one recorder per simulator: ALOHA (`aloha`: the scripts' geometry,
`aloha_episode`: a script run in gym-aloha's simulations, `aloha_recorder`) and Franka Kitchen (`kitchen`,
`kitchen_recorder`); `options`: the checks they share; `cli`: `lerobot-meat-scripted`."""
