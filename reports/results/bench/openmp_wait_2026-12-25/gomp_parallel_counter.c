/* One-off counter behind the README's "about eight parallel regions per iteration" (2026-12-25): wraps libgomp's
 * GOMP_parallel, counts calls and the seconds inside them, split by caller (torch's libraries or anything else,
 * which is numba here), and prints both at exit.
 *   gcc -O2 -shared -fPIC -o libcounter.so gomp_parallel_counter.c -ldl
 *   LD_PRELOAD=$PWD/libcounter.so .venv/bin/python -m rawslam_exp.bench slam --frames 30 --methods ours_hdr --sizes default --profile
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
typedef void (*gp_t)(void (*)(void*), void*, unsigned, unsigned);
static gp_t real;
static unsigned long n_calls[2]; static double t_total[2];
static double now(){struct timespec t; clock_gettime(CLOCK_MONOTONIC,&t); return t.tv_sec+1e-9*t.tv_nsec;}
void GOMP_parallel(void (*fn)(void*), void* data, unsigned nt, unsigned flags){
  if(!real) real=(gp_t)dlsym(RTLD_NEXT,"GOMP_parallel");
  Dl_info info; int k=0;
  if(dladdr(__builtin_return_address(0), &info) && info.dli_fname && strstr(info.dli_fname,"torch")) k=1;
  double t0=now(); real(fn,data,nt,flags); t_total[k]+=now()-t0; n_calls[k]++;
}
__attribute__((destructor)) static void report(){ fprintf(stderr,"SHIM other(numba) %lu calls %.3f s; torch %lu calls %.3f s\n", n_calls[0], t_total[0], n_calls[1], t_total[1]); }
