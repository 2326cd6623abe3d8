"""What other layouts of a protobuf session would take: bytes per joint and tick, and zstd's cost.

usage: session_layouts.py SESSION.mcap [ZSTD_LEVEL]

Reads the joint states (and `/pilot/truth`) of a `ccp run --encoding protobuf` session with the
Python `mcap` package and lays the same values out again, one second (1,000 ticks) per
compressed block as the writer's chunks: as written (one message per joint and tick with its
MCAP record header), without the truth, columnar (`f64` byte planes, XOR with the previous
value, `f32`, fixed point), and one message per tick with `float` fields; then times zstd at
levels 3, 1, -1, -5 and lz4 on the stream as written (CPU per MB). Prints Markdown rows
(docs/performance.md, "What ≤ 50 bytes per joint and tick would take"). A measurement, not a
format: nothing here is read back by ccp. Runs in the test venv (`make venv`: `mcap` brings
zstandard and lz4, TMotorCANControl brings numpy).
"""
import sys, collections, struct, zstandard, numpy as np
from mcap.reader import make_reader
path=sys.argv[1]; level=int(sys.argv[2]) if len(sys.argv)>2 else 1
def fields(b):
    i=0; out={}
    def varint():
        nonlocal i
        v=0; s=0
        while True:
            c=b[i]; i+=1; v|=(c&0x7f)<<s; s+=7
            if c<0x80: return v
    while i<len(b):
        k=varint(); n,w=k>>3,k&7
        if w==0: out[n]=varint()
        elif w==1: out[n]=struct.unpack_from('<d',b,i)[0]; i+=8
        elif w==2:
            l=varint(); out[n]=bytes(b[i:i+l]); i+=l
    return out
rows=collections.defaultdict(list); raw=collections.defaultdict(list); times=collections.defaultdict(list)
truth=[]
with open(path,'rb') as f:
    for schema, ch, msg in make_reader(f).iter_messages():
        if ch.topic.startswith('/joint/'):
            d=fields(msg.data); rows[ch.topic].append(d); raw[ch.topic].append(msg.data); times[ch.topic].append(msg.log_time)
        elif ch.topic=='/pilot/truth':
            truth.append(msg.data)
topics=sorted(rows); nj=len(topics); ticks=len(rows[topics[0]])
# float field numbers: those with float values
fl=sorted(n for n,v in rows[topics[0]][0].items() if isinstance(v,float))
it=sorted(n for n,v in rows[topics[0]][0].items() if isinstance(v,int))
print(f"{path}: {nj} joints, {ticks} ticks, {len(fl)} float fields, level {level}")
C=zstandard.ZstdCompressor(level=level)
CHUNK=1000  # ticks per chunk (1 s at 1 kHz)
hdr=lambda t,seq,ch: struct.pack('<BQHIQQ',5,0,ch,seq,t,t)
def per(total): return total/(ticks*nj)
def chunked(make):
    tot=0
    for s in range(0,ticks,CHUNK):
        tot+=len(C.compress(make(s,min(ticks,s+CHUNK))))
    return tot
# 1: as now: messages with MCAP record headers, in tick order, joints interleaved (+ truth)
def now(with_truth):
    def mk(a,b):
        out=bytearray()
        for k in range(a,b):
            for ci,t in enumerate(topics):
                out+=hdr(times[t][k],k,ci); out+=raw[t][k]
            if with_truth and truth: out+=hdr(times[topics[0]][k],k,9); out+=truth[k]
        return bytes(out)
    return chunked(mk)
def arr(t,a,b,conv):
    return np.array([[r[n] for n in fl] for r in rows[t][a:b]],dtype=np.float64)
def columnar(kind):
    def mk(a,b):
        out=bytearray()
        for t in topics:
            x=arr(t,a,b,None)
            if kind=='f64': y=x.copy().view(np.uint64)
            elif kind=='xor': u=x.view(np.uint64); y=u.copy(); y[1:]^=u[:-1]
            elif kind=='f32': y=x.astype(np.float32).view(np.uint32)
            elif kind=='f32xor': u=x.astype(np.float32).view(np.uint32); y=u.copy(); y[1:]^=u[:-1]
            elif kind=='fix': # fixed point 1e-6 units, delta coded int32
                q=np.round(np.nan_to_num(x)*1e6).astype(np.int64); y=q.copy(); y[1:]-=q[:-1]; y=y.astype(np.int32).view(np.uint32)
            y=np.ascontiguousarray(y.T)  # column after column
            bs=y.view(np.uint8).reshape(y.shape[0],y.shape[1],-1)
            out+=np.ascontiguousarray(bs.transpose(0,2,1)).tobytes()  # byte planes per column
            # the integer fields as delta varint-ish int64 columns
            ints=np.array([[r[n] for n in it] for r in rows[t][a:b]],dtype=np.int64)
            d=ints.copy(); d[1:]-=ints[:-1]; out+=d.T.astype(np.int32).tobytes()
        return bytes(out)
    return chunked(mk)
res=[("as written (one message per joint and tick, with /pilot/truth)", now(True)),
     ("as written, without /pilot/truth", now(False)),
     ("columnar f64, byte planes (bit for bit)", columnar('f64')),
     ("columnar f64, XOR with previous, byte planes (bit for bit)", columnar('xor')),
     ("columnar f32, byte planes", columnar('f32')),
     ("columnar f32, XOR with previous, byte planes", columnar('f32xor')),
     ("columnar fixed point 1e-6, delta", columnar('fix'))]
for name,tot in res: print(f"| {name} | {per(tot):.1f} |")

# Compression cost of the stream as written: CPU seconds per MB for zstd levels and lz4.
import time, lz4.frame
def stream(a,b):
    out=bytearray()
    for k in range(a,b):
        for ci,t in enumerate(topics):
            out+=hdr(times[t][k],k,ci); out+=raw[t][k]
        if truth: out+=hdr(times[topics[0]][k],k,9); out+=truth[k]
    return bytes(out)
chunks=[stream(s,min(ticks,s+CHUNK)) for s in range(0,ticks,CHUNK)]
mb=sum(map(len,chunks))/1e6
def cost(fn):
    best=1e9
    for _ in range(3):
        t0=time.process_time(); n=sum(len(fn(c)) for c in chunks); best=min(best,time.process_time()-t0)
    return best, n
for name,fn in [("zstd 3",zstandard.ZstdCompressor(level=3).compress),("zstd 1",zstandard.ZstdCompressor(level=1).compress),
                ("zstd -1",zstandard.ZstdCompressor(level=-1).compress),("zstd -5",zstandard.ZstdCompressor(level=-5).compress),
                ("lz4",lambda c: lz4.frame.compress(c, compression_level=0))]:
    t,n=cost(fn)
    print(f"| {name} | {n/(ticks*nj):.1f} B per joint and tick | {1e3*t/mb:.2f} ms CPU per MB ({mb/t:.0f} MB/s) |")

# One protobuf message per joint and tick as now, but every double a float (fixed32).
def as_f32(b):
    out=bytearray(); i=0
    def varint():
        nonlocal i
        v=0; s=0
        while True:
            c=b[i]; i+=1; v|=(c&0x7f)<<s; s+=7
            if c<0x80: return v
    def put(v):
        while v>=0x80: out.append((v&0x7f)|0x80); v>>=7
        out.append(v)
    while i<len(b):
        k=varint(); n,w=k>>3,k&7
        if w==0: put(k); put(varint())
        elif w==1: put(n<<3|5); out.extend(struct.pack('<f',struct.unpack_from('<d',b,i)[0])); i+=8
        elif w==2: l=varint(); put(k); put(l); out.extend(b[i:i+l]); i+=l
    return bytes(out)
def f32msgs(a,b):
    out=bytearray()
    for k in range(a,b):
        for ci,t in enumerate(topics):
            m=as_f32(raw[t][k]); out+=hdr(times[t][k],k,ci); out+=m
    return bytes(out)
print(f"| one message per joint and tick, float (f32) fields, without truth | {per(chunked(f32msgs)):.1f} |")
