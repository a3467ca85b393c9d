"""The heading-error leaderboard: a versioned scenario suite, sandboxed evaluation, a store, reports."""
