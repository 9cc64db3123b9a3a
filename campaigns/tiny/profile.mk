# `make figures PROFILE=tiny`: the whole DAG on the least data that exercises it (the tests run it).
DATASET_N := 256
VAE_EPOCHS := 2
BETAVAE_EPOCHS := 2
CAMPAIGNS := sim
