using System;
using System.Collections.Generic;
using System.Runtime.InteropServices;
using System.Threading;

namespace Bcssn.Sim.Transport
{
    /// <summary>
    /// <see cref="ITransport"/> over zenoh-c 1.x (P/Invoke into the native library "zenohc", which the user installs
    /// under Assets/Plugins, see the README). Opens a Zenoh session in client mode connected to the given endpoints,
    /// multicast scouting off, as the server expects. Subscriber and reply callbacks run on Zenoh's threads: they only
    /// copy the payload into a managed array and hand it on (the session queues it for its own thread).
    /// Every declaration is undeclared before the session closes, whatever order the caller disposes them in.
    /// </summary>
    public sealed class ZenohTransport : ITransport
    {
        // Static, so that the delegates behind the native function pointers live as long as the process.
        private static readonly ZenohNative.SampleCallback OnSampleDelegate = OnSample;
        private static readonly ZenohNative.ReplyCallback OnReplyDelegate = OnReply;
        private static readonly ZenohNative.DropCallback OnDropDelegate = OnDrop;

        private readonly object gate = new object();
        private readonly HashSet<NativeHandle> declarations = new HashSet<NativeHandle>();
        private IntPtr session;

        /// <summary>Opens the session; <paramref name="endpoints"/> like "tcp/127.0.0.1:7447".</summary>
        /// <exception cref="ZenohException">The configuration was refused or no session could be opened.</exception>
        /// <exception cref="DllNotFoundException">libzenohc is not installed.</exception>
        public ZenohTransport(params string[] endpoints) : this(null, endpoints)
        {
        }

        /// <summary>Opens the session on a Zenoh JSON5 config file (TLS, user/password: what `bcssn-sim secure-setup`
        /// writes for a world), with client mode and no multicast laid over it; <paramref name="endpoints"/>, when
        /// any are given, replace the file's.</summary>
        public static ZenohTransport FromConfigFile(string configFile, params string[] endpoints)
        {
            if (configFile == null) throw new ArgumentNullException(nameof(configFile));
            return new ZenohTransport(configFile, endpoints);
        }

        private ZenohTransport(string configFile, string[] endpoints)
        {
            IntPtr config = ZenohNative.Allocate();
            try
            {
                if (configFile != null)
                    Check(ZenohNative.zc_config_from_file(config, configFile), "zc_config_from_file " + configFile);
                else
                    Check(ZenohNative.z_config_default(config), "z_config_default");
                IntPtr loaned = ZenohNative.z_config_loan_mut(config);
                Check(ZenohNative.zc_config_insert_json5(loaned, "mode", "\"client\""), "config mode");
                Check(ZenohNative.zc_config_insert_json5(loaned, "scouting/multicast/enabled", "false"), "config scouting");
                Check(ZenohNative.zc_config_insert_json5(loaned, "transport/shared_memory/enabled", "false"), "config shared memory");
                if (configFile == null || endpoints.Length > 0)
                    Check(ZenohNative.zc_config_insert_json5(loaned, "connect/endpoints", JsonList(endpoints)), "config connect/endpoints");
                session = ZenohNative.Allocate();
                int result = ZenohNative.z_open(session, config, IntPtr.Zero);
                if (result != 0)
                {
                    Marshal.FreeHGlobal(session);
                    session = IntPtr.Zero;
                    throw new ZenohException("z_open failed (" + result + "): is a Zenoh router (bcssn-sim serve) listening on " + string.Join(", ", endpoints) + "?");
                }
            }
            finally
            {
                Marshal.FreeHGlobal(config); // z_open consumed (moved) the config; the buffer itself is ours.
            }
        }

        /// <inheritdoc/>
        public void Put(string key, byte[] payload)
        {
            lock (gate)
            {
                using (var keyexpr = new ViewKeyexpr(key))
                {
                    IntPtr loaned = Loaned();
                    IntPtr bytes = OwnedBytes(payload);
                    // z_put moves (consumes) the bytes whatever it returns; the buffer that held them is ours.
                    try { Check(ZenohNative.z_put(loaned, keyexpr.Loaned, bytes, IntPtr.Zero), "z_put " + key); }
                    finally { Marshal.FreeHGlobal(bytes); }
                }
            }
        }

        /// <inheritdoc/>
        public IDisposable Subscribe(string key, Action<string, byte[]> onSample)
        {
            lock (gate)
            {
                using (var keyexpr = new ViewKeyexpr(key))
                {
                    IntPtr loaned = Loaned();
                    IntPtr subscriber = ZenohNative.Allocate();
                    // The closure is moved into zenoh-c, which calls its drop (freeing the handle) even when declaring fails.
                    ZenohNative.Closure closure = NewClosure(new SampleSink(key, onSample), OnSampleDelegate);
                    int result = ZenohNative.z_declare_subscriber(loaned, subscriber, keyexpr.Loaned, ref closure, IntPtr.Zero);
                    if (result != 0)
                    {
                        Marshal.FreeHGlobal(subscriber);
                        throw new ZenohException("z_declare_subscriber " + key + " failed (" + result + ")");
                    }
                    return Track(new NativeHandle(this, subscriber, ZenohNative.z_undeclare_subscriber));
                }
            }
        }

        /// <inheritdoc/>
        public byte[] Query(string key, byte[] payload, TimeSpan timeout)
        {
            var pending = new PendingQuery();
            lock (gate)
            {
                using (var keyexpr = new ViewKeyexpr(key))
                {
                    IntPtr loaned = Loaned();
                    IntPtr options = ZenohNative.Allocate();
                    IntPtr bytes = OwnedBytes(payload);
                    try
                    {
                        ZenohNative.z_get_options_default(options);
                        // z_get moves the payload out of the options and the closure out of `closure` (its drop ends the query).
                        Marshal.WriteIntPtr(options, ZenohNative.GetOptionsPayloadOffset, bytes);
                        ZenohNative.Closure closure = NewClosure(pending, OnReplyDelegate);
                        Check(ZenohNative.z_get(loaned, keyexpr.Loaned, "", ref closure, options), "z_get " + key);
                    }
                    finally
                    {
                        Marshal.FreeHGlobal(options);
                        Marshal.FreeHGlobal(bytes);
                    }
                }
            }
            return pending.Wait(timeout);
        }

        /// <inheritdoc/>
        public IDisposable DeclareLivelinessToken(string key)
        {
            lock (gate)
            {
                using (var keyexpr = new ViewKeyexpr(key))
                {
                    IntPtr loaned = Loaned();
                    IntPtr token = ZenohNative.Allocate();
                    int result = ZenohNative.z_liveliness_declare_token(loaned, token, keyexpr.Loaned, IntPtr.Zero);
                    if (result != 0)
                    {
                        Marshal.FreeHGlobal(token);
                        throw new ZenohException("z_liveliness_declare_token " + key + " failed (" + result + ")");
                    }
                    return Track(new NativeHandle(this, token, ZenohNative.z_liveliness_undeclare_token));
                }
            }
        }

        /// <summary>Undeclares whatever is still declared, then closes the session. Later calls do nothing.</summary>
        public void Dispose()
        {
            lock (gate)
            {
                if (session == IntPtr.Zero) return;
                foreach (NativeHandle declaration in new List<NativeHandle>(declarations)) declaration.Undeclare();
                declarations.Clear();
                ZenohNative.z_close(ZenohNative.z_session_loan_mut(session), IntPtr.Zero);
                ZenohNative.z_session_drop(session);
                Marshal.FreeHGlobal(session);
                session = IntPtr.Zero;
            }
        }

        /// <summary>
        /// Stops zenoh-c's runtime (its threads end). Call it once, as the process ends, after every transport is
        /// disposed; zenoh cannot be used again in this process. Without it a mono process hangs on exit: at shutdown
        /// mono aborts every thread it knows and waits for each, and a Zenoh thread becomes known to mono by running a
        /// callback, then blocks in native code forever. Never in the Unity editor (it keeps one process for many plays).
        /// </summary>
        public static void StopRuntime() { ZenohNative.zc_stop_z_runtime(); }

        private NativeHandle Track(NativeHandle handle)
        {
            declarations.Add(handle);
            return handle;
        }

        /// <summary>Undeclares <paramref name="handle"/> unless the session has already closed (and undeclared it).</summary>
        private void Release(NativeHandle handle)
        {
            lock (gate)
            {
                if (declarations.Remove(handle)) handle.Undeclare();
            }
        }

        private IntPtr Loaned()
        {
            if (session == IntPtr.Zero) throw new ObjectDisposedException("ZenohTransport");
            return ZenohNative.z_session_loan(session);
        }

        /// <summary>A zenoh-c closure whose context is a GC handle on <paramref name="target"/>, freed by <see cref="OnDrop"/>.</summary>
        private static ZenohNative.Closure NewClosure(object target, Delegate call)
        {
            return new ZenohNative.Closure
            {
                Context = GCHandle.ToIntPtr(GCHandle.Alloc(target)),
                Call = Marshal.GetFunctionPointerForDelegate(call),
                Drop = Marshal.GetFunctionPointerForDelegate(OnDropDelegate),
            };
        }

        private static IntPtr OwnedBytes(byte[] payload)
        {
            IntPtr bytes = ZenohNative.Allocate();
            int result = ZenohNative.z_bytes_copy_from_buf(bytes, payload, (UIntPtr)payload.Length);
            if (result != 0)
            {
                Marshal.FreeHGlobal(bytes);
                throw new ZenohException("z_bytes_copy_from_buf failed (" + result + ")");
            }
            return bytes;
        }

        private static byte[] CopyPayload(IntPtr loanedSample)
        {
            IntPtr slice = ZenohNative.Allocate();
            try
            {
                Check(ZenohNative.z_bytes_to_slice(ZenohNative.z_sample_payload(loanedSample), slice), "z_bytes_to_slice");
                IntPtr loaned = ZenohNative.z_slice_loan(slice);
                var data = new byte[(int)ZenohNative.z_slice_len(loaned)];
                if (data.Length > 0) Marshal.Copy(ZenohNative.z_slice_data(loaned), data, 0, data.Length);
                ZenohNative.z_slice_drop(slice);
                return data;
            }
            finally
            {
                Marshal.FreeHGlobal(slice);
            }
        }

        [MonoPInvokeCallback(typeof(ZenohNative.SampleCallback))]
        private static void OnSample(IntPtr loanedSample, IntPtr context)
        {
            var sink = (SampleSink)GCHandle.FromIntPtr(context).Target;
            // An exception must never unwind into native code; the session decodes (and drops) bad samples itself.
            try { sink.Handler(sink.Key, CopyPayload(loanedSample)); }
            catch (Exception) { }
        }

        [MonoPInvokeCallback(typeof(ZenohNative.ReplyCallback))]
        private static void OnReply(IntPtr loanedReply, IntPtr context)
        {
            var pending = (PendingQuery)GCHandle.FromIntPtr(context).Target;
            try
            {
                if (ZenohNative.z_reply_is_ok(loanedReply)) pending.Offer(CopyPayload(ZenohNative.z_reply_ok(loanedReply)));
            }
            catch (Exception) { pending.Offer(null); }
        }

        [MonoPInvokeCallback(typeof(ZenohNative.DropCallback))]
        private static void OnDrop(IntPtr context)
        {
            GCHandle handle = GCHandle.FromIntPtr(context);
            var pending = handle.Target as PendingQuery;
            if (pending != null) pending.Finish();
            handle.Free();
        }

        private static void Check(int result, string what)
        {
            if (result != 0) throw new ZenohException(what + " failed (" + result + ")");
        }

        private static string JsonList(string[] items)
        {
            var quoted = new List<string>();
            foreach (string item in items) quoted.Add(Protocol.PythonJson.QuoteString(item));
            return "[" + string.Join(",", quoted.ToArray()) + "]";
        }

        /// <summary>A z_view_keyexpr_t over a copy of the key string that lives as long as the view.</summary>
        private sealed class ViewKeyexpr : IDisposable
        {
            private readonly IntPtr text;
            private readonly IntPtr view;

            public ViewKeyexpr(string key)
            {
                text = Marshal.StringToHGlobalAnsi(key);
                view = ZenohNative.Allocate();
                int result = ZenohNative.z_view_keyexpr_from_str(view, text);
                if (result != 0)
                {
                    Dispose();
                    throw new ZenohException("'" + key + "' is not a valid key expression (" + result + ")");
                }
                Loaned = ZenohNative.z_view_keyexpr_loan(view);
            }

            public IntPtr Loaned { get; private set; }

            public void Dispose()
            {
                Marshal.FreeHGlobal(view);
                Marshal.FreeHGlobal(text);
            }
        }

        /// <summary>A declared subscriber or token: undeclared (moved) and freed once, by its own dispose or the session's.</summary>
        private sealed class NativeHandle : IDisposable
        {
            private readonly ZenohTransport owner;
            private readonly Func<IntPtr, sbyte> undeclare;
            private IntPtr owned;

            public NativeHandle(ZenohTransport owner, IntPtr owned, Func<IntPtr, sbyte> undeclare)
            {
                this.owner = owner;
                this.owned = owned;
                this.undeclare = undeclare;
            }

            public void Dispose() { owner.Release(this); }

            /// <summary>Called under the transport's gate while its session is open.</summary>
            public void Undeclare()
            {
                if (owned == IntPtr.Zero) return;
                undeclare(owned);
                Marshal.FreeHGlobal(owned);
                owned = IntPtr.Zero;
            }
        }

        private sealed class SampleSink
        {
            public SampleSink(string key, Action<string, byte[]> handler) { Key = key; Handler = handler; }
            public string Key { get; private set; }
            public Action<string, byte[]> Handler { get; private set; }
        }

        /// <summary>The first reply of one query, or the end of the query (all replies in / no queryable / zenoh timeout).</summary>
        private sealed class PendingQuery
        {
            private byte[] reply;
            private bool done;

            public void Offer(byte[] payload)
            {
                lock (this)
                {
                    if (reply == null) reply = payload;
                    done = true;
                    Monitor.PulseAll(this);
                }
            }

            public void Finish() { Offer(null); }

            public byte[] Wait(TimeSpan timeout)
            {
                DateTime deadline = DateTime.UtcNow + timeout;
                lock (this)
                {
                    while (!done)
                    {
                        TimeSpan left = deadline - DateTime.UtcNow;
                        if (left <= TimeSpan.Zero || !Monitor.Wait(this, left)) break;
                    }
                    return reply;
                }
            }
        }
    }

    /// <summary>A zenoh-c call failed.</summary>
    public sealed class ZenohException : Exception
    {
        /// <summary>Creates the error.</summary>
        public ZenohException(string message) : base(message) { }
    }
}
