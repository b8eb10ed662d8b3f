/*
 * A star tracker's front end in C over citlalli's wire protocol (startracker/wire.py,
 * docs/plugins.md).
 *
 * It connects to CITLALLI_TRACKER_ADDR (a Unix socket, unix:PATH, or TCP, tcp:HOST:PORT), reads
 * each FRAME, finds the star spots (background and noise from the frame's median and MAD, pixels
 * above median + k * 1.4826 MAD, 8-connected blobs, intensity-weighted centroids above the
 * median) and answers with an OUTPUT that carries the centroids, brightest first, and its own
 * compute time. With --centroids the reason is CENTROIDS: the simulator identifies and solves
 * them with its own tracker (lost in space, tracking, its mode logic), so this front end flies
 * lis-to-tracking by itself (examples/c-tracker/c-tracker.toml). Without it the reason is
 * NO_MATCH (it identifies no stars: pair it with your own lost-in-space code) or TOO_FEW_STARS.
 * It speaks protocols 1, 2 and 3 (2 and 3: a HELLO record before the first frame, skipped here: a
 * tracker that identifies stars itself would read the epoch and the catalogue from it; 3: each
 * FRAME header is followed by a 24-byte extension with the observer's velocity v_obs_i_m_s,
 * read and ignored here: centroids need no aberration correction, and the simulator's own
 * tracker corrects the attitude it solves from them). It exits at END.
 *
 * Build: cc -O2 -o centroid_tracker centroid_tracker.c -lm
 * Use:   [star_tracker] plugin = "external", [star_tracker.external] command =
 *        ["./centroid_tracker", "5.0", "--centroids"] (the detection threshold k; default 5).
 */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#define FRAME_HEADER 368
#define FRAME_EXTENSION 24 /* protocol 3: v_obs_i_m_s[3], float64, after a FRAME header */
#define OUTPUT_HEADER 168
#define MAX_SPOTS 4096

static int read_all(int fd, void *buf, size_t n) {
    uint8_t *p = buf;
    while (n > 0) {
        ssize_t k = recv(fd, p, n, 0);
        if (k <= 0) return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static int write_all(int fd, const void *buf, size_t n) {
    const uint8_t *p = buf;
    while (n > 0) {
        ssize_t k = send(fd, p, n, 0);
        if (k <= 0) return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

/* Little-endian readers and writers (the protocol's byte order, whatever the host's). */
static uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint64_t get_u64(const uint8_t *p) {
    return (uint64_t)get_u32(p) | (uint64_t)get_u32(p + 4) << 32;
}
static void put_u32(uint8_t *p, uint32_t v) {
    for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put_f64(uint8_t *p, double x) {
    uint64_t v;
    memcpy(&v, &x, 8);
    for (int i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
}

typedef struct { double u, v, flux; } Spot;

static int by_flux(const void *a, const void *b) {
    double fa = ((const Spot *)a)->flux, fb = ((const Spot *)b)->flux;
    return (fa < fb) - (fa > fb);
}

static int cmp_u16(const void *a, const void *b) {
    return (int)*(const uint16_t *)a - (int)*(const uint16_t *)b;
}

/* Median and MAD of every 7th pixel. */
static void background(const uint16_t *img, size_t n, double *med, double *sigma) {
    size_t m = n / 7 + 1, k = 0;
    uint16_t *s = malloc(m * sizeof *s);
    for (size_t i = 0; i < n && k < m; i += 7) s[k++] = img[i];
    qsort(s, k, sizeof *s, cmp_u16);
    *med = s[k / 2];
    for (size_t i = 0; i < k; i++) {
        int d = (int)s[i] - (int)*med;
        s[i] = (uint16_t)(d < 0 ? -d : d);
    }
    qsort(s, k, sizeof *s, cmp_u16);
    *sigma = 1.4826 * s[k / 2];
    if (*sigma < 0.5) *sigma = 0.5;
    free(s);
}

/* 8-connected blobs above the threshold, flood-filled with an explicit stack (both buffers
 * kept across frames: a fresh 5 MB of them per frame cost ~20 ms of page faults). */
static int find_spots(const uint16_t *img, int w, int h, double k, Spot *out) {
    static uint8_t *seen = NULL;
    static int32_t *stack = NULL;
    static size_t cap = 0;
    size_t n = (size_t)w * h;
    double med, sig;
    background(img, n, &med, &sig);
    double thr = med + k * sig;
    if (n > cap) {
        free(seen);
        free(stack);
        seen = malloc(n);
        stack = malloc(n * sizeof *stack);
        cap = n;
    }
    memset(seen, 0, n);
    int count = 0;
    for (size_t i = 0; i < n; i++) {
        if (seen[i] || img[i] <= thr) continue;
        double s = 0, su = 0, sv = 0;
        int area = 0, top = 0;
        stack[top++] = (int32_t)i;
        seen[i] = 1;
        while (top > 0) {
            int32_t p = stack[--top];
            int x = p % w, y = p / w;
            double f = img[p] - med;
            s += f; su += f * x; sv += f * y; area++;
            for (int dy = -1; dy <= 1; dy++)
                for (int dx = -1; dx <= 1; dx++) {
                    int xx = x + dx, yy = y + dy;
                    if (xx < 0 || yy < 0 || xx >= w || yy >= h) continue;
                    int32_t q = yy * w + xx;
                    if (!seen[q] && img[q] > thr) { seen[q] = 1; stack[top++] = q; }
                }
        }
        if (area >= 2 && s > 0 && count < MAX_SPOTS) {
            out[count].u = su / s;
            out[count].v = sv / s;
            out[count].flux = s;
            count++;
        }
    }
    qsort(out, (size_t)count, sizeof *out, by_flux);
    return count;
}

int main(int argc, char **argv) {
    double k = 5.0;
    int centroids_only = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--centroids") == 0) centroids_only = 1;
        else k = atof(argv[i]);
    }
    const char *addr = getenv("CITLALLI_TRACKER_ADDR"); /* unix:PATH or tcp:HOST:PORT */
    int fd = -1;
    if (addr && strncmp(addr, "unix:", 5) == 0) {
        struct sockaddr_un su = {0};
        su.sun_family = AF_UNIX;
        if (strlen(addr + 5) >= sizeof su.sun_path) return 2;
        strcpy(su.sun_path, addr + 5);
        fd = socket(AF_UNIX, SOCK_STREAM, 0);
        if (fd < 0 || connect(fd, (struct sockaddr *)&su, sizeof su) != 0) {
            perror("centroid_tracker: connect");
            return 1;
        }
    } else if (addr && strncmp(addr, "tcp:", 4) == 0 && strrchr(addr + 4, ':')) {
        char host[64];
        const char *colon = strrchr(addr + 4, ':');
        size_t hl = (size_t)(colon - (addr + 4));
        if (hl >= sizeof host) return 2;
        memcpy(host, addr + 4, hl);
        host[hl] = 0;
        struct sockaddr_in sa = {0};
        sa.sin_family = AF_INET;
        sa.sin_port = htons((uint16_t)atoi(colon + 1));
        if (inet_pton(AF_INET, host, &sa.sin_addr) != 1) return 2;
        fd = socket(AF_INET, SOCK_STREAM, 0);
        if (fd < 0 || connect(fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
            perror("centroid_tracker: connect");
            return 1;
        }
        int one = 1;
        setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    } else {
        fprintf(stderr, "centroid_tracker: CITLALLI_TRACKER_ADDR (unix:PATH or tcp:HOST:PORT) "
                        "is not set\n");
        return 2;
    }
    /* Shared frames (pixels = "shared-memory"): the file the simulator names, mapped once. */
    const uint8_t *shared = NULL;
    size_t shared_size = 0;
    const char *frames = getenv("CITLALLI_TRACKER_FRAMES");
    if (frames) {
        int sfd = open(frames, O_RDONLY);
        struct stat st;
        if (sfd < 0 || fstat(sfd, &st) != 0) {
            perror("centroid_tracker: shared frames");
            return 1;
        }
        shared_size = (size_t)st.st_size;
        shared = mmap(NULL, shared_size, PROT_READ, MAP_SHARED, sfd, 0);
        close(sfd);
        if (shared == MAP_FAILED) {
            perror("centroid_tracker: mmap");
            return 1;
        }
    }
    uint8_t head[FRAME_HEADER];
    Spot *spots = malloc(MAX_SPOTS * sizeof *spots);
    /* Buffers kept across frames: a fresh 2 MiB allocation per frame costs its page faults. */
    uint8_t *raw = NULL, *rep = NULL;
    uint16_t *img = NULL;
    size_t cap = 0;
    while (read_all(fd, head, FRAME_HEADER) == 0) {
        uint16_t version = get_u16(head + 4), kind = get_u16(head + 6);
        if (memcmp(head, "CTLF", 4) != 0 || version < 1 || version > 3) {
            fprintf(stderr, "centroid_tracker: not a version-1, -2 or -3 frame record\n");
            return 1;
        }
        if (kind == 2) break; /* END */
        if (kind == 3) { /* HELLO (protocols 2, 3): 368 bytes here, then the catalogue's path */
            uint32_t size = get_u32(head + 8);
            uint8_t skip[256];
            for (uint32_t left = size > FRAME_HEADER ? size - FRAME_HEADER : 0; left > 0;) {
                uint32_t m = left < sizeof skip ? left : (uint32_t)sizeof skip;
                if (read_all(fd, skip, m) != 0) return 1;
                left -= m;
            }
            continue;
        }
        if (version >= 3) { /* the velocity (flag 64): a front end has no use for it */
            uint8_t ext[FRAME_EXTENSION];
            if (read_all(fd, ext, FRAME_EXTENSION) != 0) return 1;
        }
        uint32_t seq = get_u32(head + 8), w = get_u32(head + 12), h = get_u32(head + 16);
        size_t n = (size_t)w * h;
        if (n > cap) {
            free(raw);
            free(img);
            free(rep);
            raw = malloc(2 * n);
            img = malloc(n * sizeof *img);
            rep = malloc(OUTPUT_HEADER + 16 * (size_t)MAX_SPOTS);
            cap = n;
        }
        const uint8_t *px = raw;
        if (get_u32(head + 20) & 32) { /* the pixels are in the shared frame file */
            uint64_t off = get_u64(head + 360);
            if (!shared || off + 2 * n > shared_size) return 1;
            px = shared + off;
        } else if (read_all(fd, raw, 2 * n) != 0) {
            return 1;
        }
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (size_t i = 0; i < n; i++) img[i] = get_u16(px + 2 * i);
        int count = find_spots(img, (int)w, (int)h, k, spots);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double ms = (t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) * 1e-6;
        size_t size = OUTPUT_HEADER + 16 * (size_t)count;
        memset(rep, 0, OUTPUT_HEADER);
        memcpy(rep, "CTLR", 4);
        put_u16(rep + 4, version);
        put_u16(rep + 6, 1);
        put_u32(rep + 8, seq);
        rep[12] = rep[13] = 0; /* lost in space, before and after */
        const char *reason = centroids_only ? "CENTROIDS" : count < 4 ? "TOO_FEW_STARS" : "NO_MATCH";
        memcpy(rep + 16, reason, strlen(reason));
        put_f64(rep + 144, ms);
        put_f64(rep + 152, 0.0 / 0.0); /* no residual */
        put_u32(rep + 160, (uint32_t)count);
        put_u32(rep + 164, 0);
        for (int i = 0; i < count; i++) {
            put_f64(rep + OUTPUT_HEADER + 16 * i, spots[i].u);
            put_f64(rep + OUTPUT_HEADER + 16 * i + 8, spots[i].v);
        }
        if (write_all(fd, rep, size) != 0) return 1;
    }
    free(raw);
    free(img);
    free(rep);
    free(spots);
    close(fd);
    return 0;
}
