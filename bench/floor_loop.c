/* The control cycle's floor without ROS, in C (bench/bench_floor.py compiles and runs it).
 * A loop at 200 Hz: sleep to an absolute deadline, take every datagram waiting on a loopback
 * UDP socket (a "state" a second thread sends every 5 ms), send one (a "command"); prints the
 * loop thread's CPU time per cycle. CYCLES is given at compile time. */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#define PERIOD_NS 5000000L

static struct sockaddr_in loop_address, plant_address;

static void add_ns(struct timespec *t, long ns) {
  t->tv_nsec += ns;
  while (t->tv_nsec >= 1000000000L) {
    t->tv_nsec -= 1000000000L;
    t->tv_sec++;
  }
}

/* A UDP socket on 127.0.0.1, a port the kernel chooses; its address in *address. */
static int bound_socket(struct sockaddr_in *address) {
  int udp = socket(AF_INET, SOCK_DGRAM, 0);
  socklen_t size = sizeof *address;
  memset(address, 0, sizeof *address);
  address->sin_family = AF_INET;
  address->sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  bind(udp, (struct sockaddr *)address, sizeof *address);
  getsockname(udp, (struct sockaddr *)address, &size);
  return udp;
}

static int plant_socket;

static void *send_states(void *unused) {
  char buffer[256] = {0};
  struct timespec deadline;
  clock_gettime(CLOCK_MONOTONIC, &deadline);
  for (;;) {
    add_ns(&deadline, PERIOD_NS);
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, 0);
    sendto(plant_socket, buffer, 120, 0, (struct sockaddr *)&loop_address, sizeof loop_address);
    while (recv(plant_socket, buffer, sizeof buffer, MSG_DONTWAIT) > 0) {
    }
  }
  return unused;
}

int main(void) {
  int loop_socket = bound_socket(&loop_address);
  plant_socket = bound_socket(&plant_address);
  pthread_t plant;
  pthread_create(&plant, 0, send_states, 0);
  char buffer[256];
  double command = 0.0;
  long taken = 0;
  struct timespec deadline, cpu_start, cpu_end;
  clock_gettime(CLOCK_MONOTONIC, &deadline);
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &cpu_start);
  for (int cycle = 0; cycle < CYCLES; cycle++) {
    add_ns(&deadline, PERIOD_NS);
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, 0);
    while (recv(loop_socket, buffer, sizeof buffer, MSG_DONTWAIT) > 0) taken++;
    command = 0.5 * command + 1.0;
    memcpy(buffer, &command, sizeof command);
    sendto(loop_socket, buffer, 16, 0, (struct sockaddr *)&plant_address, sizeof plant_address);
  }
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &cpu_end);
  double cpu_ns = (cpu_end.tv_sec - cpu_start.tv_sec) * 1e9 + (cpu_end.tv_nsec - cpu_start.tv_nsec);
  printf("C loop: %.1f us CPU per cycle (%ld states taken in %d cycles)\n",
         cpu_ns / CYCLES / 1e3, taken, CYCLES);
  return 0;
}
