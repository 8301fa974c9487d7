"""What the paper states and how it is checked: its settings (:mod:`.settings`, defined
once), its experiments as runs and rollouts (:mod:`.experiments`), its claims as data
(:mod:`.claims`) measured into verdicts (:mod:`.verdicts`), and every paper-vs-code
discrepancy with the evidence for each scenario's choice (:mod:`.discrepancies`)."""
