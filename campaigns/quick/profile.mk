# `make figures PROFILE=quick`: every figure and test at small scale, in a few minutes.
# renders; the last VALIDATION_N are held out of every training (the held-out loss), and the VAE is chosen
# among VAE_CANDIDATES trainings (seeds 0, 1, ...) by its held-out loss
DATASET_N := 4400
VALIDATION_N := 400
# 1,250 steps of 32 (the recipe's 6,260 on 10,000 images; its KL warm-up is at 40 % of its weight by then): the
# report marks both models as below recipe scale and leaves the learned-goal claims they decide undecided
VAE_EPOCHS := 10
VAE_CANDIDATES := 1
BETAVAE_EPOCHS := 10
CAMPAIGNS := sim
# the two trainings end together: no model-free runs beside the beta-VAE, every run at once after both
MODEL_FREE_FIRST :=
# the conditions beyond the paper (campaigns/quick/beyond.toml) are left out of the quick build's few minutes:
# `make figures PROFILE=quick BEYOND=beyond` adds them (40 runs, about 15 minutes more on 2 cores)
BEYOND_DEFAULT :=
