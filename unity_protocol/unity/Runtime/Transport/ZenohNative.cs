using System;
using System.Runtime.InteropServices;

namespace Bcssn.Sim.Transport
{
    /// <summary>
    /// P/Invoke declarations for zenoh-c 1.x (1.10.x recommended, matching the server's eclipse-zenoh 1.10). The
    /// repository's tests call them under mono against a zenoh-c 1.8.0 build (see the package README, "Tests").
    /// Owned/view/loaned zenoh-c objects are opaque: they live in unmanaged buffers allocated by
    /// <see cref="ZenohNative.Allocate"/>, larger than any zenoh-c 1.x type. In zenoh-c, "moving" an owned object is a
    /// pointer cast, so the owned buffer's pointer is passed where the C API takes z_moved_X_t*.
    /// Closures are plain structs {context, call, drop} (z_owned_closure_*_t, stable in 1.x).
    /// </summary>
    internal static class ZenohNative
    {
        /// <summary>libzenohc.so / zenohc.dll / libzenohc.dylib.</summary>
        public const string Library = "zenohc";

        /// <summary>Bytes reserved for one opaque zenoh-c object (z_owned_config_t is the largest, well under this).</summary>
        public const int OpaqueSize = 16 * 1024;

        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        public delegate void SampleCallback(IntPtr loanedSample, IntPtr context);

        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        public delegate void ReplyCallback(IntPtr loanedReply, IntPtr context);

        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        public delegate void DropCallback(IntPtr context);

        /// <summary>z_owned_closure_sample_t / z_owned_closure_reply_t.</summary>
        [StructLayout(LayoutKind.Sequential)]
        public struct Closure
        {
            public IntPtr Context;
            public IntPtr Call;
            public IntPtr Drop;
        }

        /// <summary>A zeroed unmanaged buffer for an opaque zenoh-c object; free with <see cref="Marshal.FreeHGlobal"/>.</summary>
        public static IntPtr Allocate()
        {
            IntPtr buffer = Marshal.AllocHGlobal(OpaqueSize);
            for (int i = 0; i < OpaqueSize; i += 8) Marshal.WriteInt64(buffer, i, 0);
            return buffer;
        }

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_config_default(IntPtr ownedConfig);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl, CharSet = CharSet.Ansi)]
        public static extern sbyte zc_config_from_file(IntPtr ownedConfig, string path);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_config_loan_mut(IntPtr ownedConfig);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl, CharSet = CharSet.Ansi)]
        public static extern sbyte zc_config_insert_json5(IntPtr loanedConfig, string key, string value);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_open(IntPtr ownedSession, IntPtr movedConfig, IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_session_loan(IntPtr ownedSession);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_session_loan_mut(IntPtr ownedSession);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_close(IntPtr loanedSession, IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern void z_session_drop(IntPtr movedSession);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern void zc_stop_z_runtime();

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_view_keyexpr_from_str(IntPtr viewKeyexpr, IntPtr nulTerminated);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_view_keyexpr_loan(IntPtr viewKeyexpr);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_bytes_copy_from_buf(IntPtr ownedBytes, byte[] data, UIntPtr length);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_bytes_to_slice(IntPtr loanedBytes, IntPtr ownedSlice);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_slice_loan(IntPtr ownedSlice);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_slice_data(IntPtr loanedSlice);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern UIntPtr z_slice_len(IntPtr loanedSlice);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern void z_slice_drop(IntPtr movedSlice);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_put(IntPtr loanedSession, IntPtr loanedKeyexpr, IntPtr movedBytes, IntPtr options);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_sample_payload(IntPtr loanedSample);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)]
        public static extern sbyte z_declare_subscriber(IntPtr loanedSession, IntPtr ownedSubscriber, IntPtr loanedKeyexpr, ref Closure movedClosure, IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_undeclare_subscriber(IntPtr movedSubscriber);

        /// <summary>z_get_options_t starts {target (enum), consolidation (struct of one enum), payload (z_moved_bytes_t*), ...} in every 1.x release.</summary>
        public const int GetOptionsPayloadOffset = 8;
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern void z_get_options_default(IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl, CharSet = CharSet.Ansi)]
        public static extern sbyte z_get(IntPtr loanedSession, IntPtr loanedKeyexpr, string parameters, ref Closure movedClosure, IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] [return: MarshalAs(UnmanagedType.I1)] public static extern bool z_reply_is_ok(IntPtr loanedReply);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern IntPtr z_reply_ok(IntPtr loanedReply);

        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)]
        public static extern sbyte z_liveliness_declare_token(IntPtr loanedSession, IntPtr ownedToken, IntPtr loanedKeyexpr, IntPtr options);
        [DllImport(Library, CallingConvention = CallingConvention.Cdecl)] public static extern sbyte z_liveliness_undeclare_token(IntPtr movedToken);
    }

    /// <summary>Marks a static method called from native code; IL2CPP (which matches the attribute by name) then emits a reverse P/Invoke wrapper.</summary>
    [AttributeUsage(AttributeTargets.Method)]
    internal sealed class MonoPInvokeCallbackAttribute : Attribute
    {
        public MonoPInvokeCallbackAttribute(Type delegateType) { DelegateType = delegateType; }

        public Type DelegateType { get; private set; }
    }
}
