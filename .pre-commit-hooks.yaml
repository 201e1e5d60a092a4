- id: qverify-check
  name: qverify stability gate
  description: Prove that the task-space controller gains in gains.yaml files stay stable.
  entry: qverify check --no-sim
  language: python
  files: (^|/)gains.*\.ya?ml$
