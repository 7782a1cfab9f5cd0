. /work/main/.venv/bin/activate
for n in "$@"; do
  PYTHONPATH=/tmp/investigate/wt-535b5dd OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 5 python exp.py /tmp/investigate/store-r$n resume $n > resume-$n.log 2>&1
  grep RESULT resume-$n.log >> results.txt
  if grep -q '"length": 174' resume-$n.log; then echo FOUND $n >> results.txt; break; fi
done
echo DONE >> results.txt
