# The paper's projected dual ascent: lambda <- max(0, lambda + 0.02 (C - delta)), lambda_0 = 1.
lr_up: null
