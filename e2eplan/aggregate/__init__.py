"""Dataset aggregation (DAgger, issue 19 3b): ``e2eplan aggregate`` flies the learned model on the
train worlds, labels the states it planned from by the expert and writes a dataset of the same
schema as render-dataset's, which ``train --dataset A --dataset B`` takes beside the first."""
